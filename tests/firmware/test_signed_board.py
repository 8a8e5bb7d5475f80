"""Signed commands end to end: `tensegrity flash` provisions and rotates the key, the host finds
it by the board's id, and the real firmware on the strict virtual board refuses the rest."""

import os
import signal
import stat
import time

import pytest
import serial
from tensegrity.link import keys
from tensegrity.link.codec import Signer, StreamDecoder, encode
from tensegrity.robots.strut import AuthError, StrutRobot

from tests.firmware.test_flash import cli, vboard  # noqa: F401 - the fixture

#: the virtual board's machine.unique_id() (firmware/virtual/machine.py), as info gives it:
#: little-endian
BOARD_ID = int.from_bytes(b"\x00\x00\x00\x00\x00\x00\x00\x2a", "little")


@pytest.fixture
def signed_board(vboard):  # noqa: F811
    root, start = vboard
    device, proc = start()
    p = cli("flash", "--port", device, "--board", "virtual")
    assert p.returncode == 0, p.stderr
    board = _Signed((root, device, p))
    board.power = (proc, start)  # for a test that cuts the power
    return board


class _Signed(tuple):
    """(root, device, flash's output), and `power`: the board's process and how to start it."""


def answers(device, frames, seconds=0.5):
    port = serial.serial_for_url(device, baudrate=115200, timeout=0.05)
    try:
        port.write(b"\x00" + b"".join(frames))
        dec = StreamDecoder()
        msgs = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msgs += dec.feed(port.read(4096))
    finally:
        port.close()
    return [m for m in msgs if m.name != "telemetry"]


def test_flash_gives_the_board_a_key_the_laptop_keeps_and_the_host_finds(signed_board):
    root, device, p = signed_board
    path = keys.key_path(BOARD_ID)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = keys.load_key(BOARD_ID)
    assert (root / "tensegrity.key").read_bytes() == key
    assert key.hex() not in p.stdout + p.stderr  # never printed
    assert "signed commands on" in p.stdout
    robot = StrutRobot(device)
    try:
        assert robot.info["signing"] is True and robot.identity["signing"] == 1
        robot.set_speeds([0.6, 0.5, 0.5])
        robot.hold(0.2)
        assert robot.telemetry.raw[12] > 0  # m1 runs
        robot.stop()
    finally:
        robot.close()


def test_unsigned_and_replayed_commands_move_nothing(signed_board):
    root, device, _ = signed_board
    time.sleep(1.1)  # fault 8 comes at most once a second: flash's own first try had one
    unsigned = encode("set_speeds", 1, m1=1, m2=1, m3=1, ttl_ms=0)
    got = answers(device, [encode("get_info", 0), unsigned])
    names = [m.name for m in got]
    assert names[:3] == ["info", "identity", "nack"] and "ack" not in names
    assert [m.raw[2] for m in got if m.name == "nack"] == [9, 9]
    assert any(m.name == "fault" and m.raw[0] == 8 for m in got)
    # a signed session recorded, then played again: refused frame by frame
    signer = Signer(keys.load_key(BOARD_ID))
    floor = next(m for m in got if m.name == "identity").fields()["counter_floor"]
    signer.raise_to(floor)
    session = [encode("get_info", 0, signer=signer)]
    session += [encode("set_speeds", 1, signer=signer, m1=0.1, m2=0.1, m3=0.1, ttl_ms=200)]
    session += [encode("stop", 2, signer=signer)]
    first = answers(device, session)
    assert [m.name for m in first if m.name in ("ack", "nack")] == ["ack"] * 3
    again = answers(device, session)
    assert [m.raw[2] for m in again if m.name == "nack"] == [9, 9, 9]
    assert not [m for m in again if m.name == "ack"]


def test_a_host_with_the_wrong_key_or_none_is_told_clearly(signed_board):
    root, device, _ = signed_board
    keys.write_key(keys.key_path(BOARD_ID), bytes(32))
    with pytest.raises(AuthError, match="refused our signature: the key in .* is not the key"):
        StrutRobot(device)
    keys.key_path(BOARD_ID).unlink()
    with pytest.raises(AuthError, match=f"id {BOARD_ID:016x}.*no key for it"):
        StrutRobot(device)
    # the owner, with the board on USB, gives it a new key through its REPL
    p = cli("flash", "--port", device, "--board", "virtual")
    assert p.returncode == 0, p.stderr
    assert "no key for it" in p.stderr and "a new key for the board" in p.stderr
    StrutRobot(device).close()


def test_a_reboot_reopens_no_replay_window_and_a_lagging_host_catches_up(signed_board):
    root, device, _ = signed_board
    signer = Signer(keys.load_key(BOARD_ID))
    got = answers(device, [encode("get_info", 0)])
    signer.raise_to(next(m for m in got if m.name == "identity").fields()["counter_floor"])
    recorded = [
        encode("get_info", 0, signer=signer),
        encode("set_speeds", 1, signer=signer, m1=0.1, m2=0.1, m3=0.1, ttl_ms=200),
    ]
    assert [m.name for m in answers(device, recorded) if m.name in ("ack", "nack")] == ["ack"] * 2
    # written before acting, in one of its two files (SPEC.md 7: each holds the value twice)
    floors = [int(p.read_text().split()[0]) for p in root.glob("tensegrity.ctr*")]
    assert max(floors) >= signer.last
    # the power cut, the floor put ahead of every host's clock (as after many reboots), and
    # the power back (the board must not be running meanwhile: it would write its own floor)
    proc, start = signed_board.power
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    ahead = Signer.clock() + (1 << 30)
    (root / "tensegrity.ctr").write_text(f"{ahead}\n{ahead}\n")
    device, _ = start()
    replayed = answers(device, recorded)
    assert [m.raw[2] for m in replayed if m.name == "nack"] == [9, 9]
    robot = StrutRobot(device)  # its clock's counters are refused, it learns the floor
    assert robot.sender.signer.last > ahead
    robot.close()


def test_rotating_the_key_and_going_back_to_unsigned(signed_board):
    root, device, _ = signed_board
    old = keys.load_key(BOARD_ID)
    p = cli("flash", "--port", device, "--board", "virtual", "--key", "new")
    assert p.returncode == 0, p.stderr
    new = keys.load_key(BOARD_ID)
    assert new != old and (root / "tensegrity.key").read_bytes() == new
    assert keys.read_key(keys.key_path(BOARD_ID).with_name(f"{BOARD_ID:016x}.key.old")) == old
    with pytest.raises(AuthError):
        StrutRobot(device, key=old)  # the old key opens nothing now
    p = cli("flash", "--port", device, "--board", "virtual", "--key", "none")
    assert p.returncode == 0, p.stderr
    assert "signed commands off" in p.stdout and not (root / "tensegrity.key").exists()
    robot = StrutRobot(device)
    assert robot.info["signing"] is False
    robot.close()


def test_a_key_file_others_can_read_is_refused(signed_board, tmp_path):
    root, device, _ = signed_board
    os.chmod(keys.key_path(BOARD_ID), 0o644)
    with pytest.raises(AuthError, match="chmod 600"):
        StrutRobot(device)
