"""`tensegrity flash` end to end, against the strict virtual board behind a pseudo-terminal."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tensegrity.flash import FlashError, board_config, firmware_files

from tests.timing import scaled


@pytest.fixture
def vboard(tmp_path):
    """A board filesystem served by `python -m tensegrity.vboard` in a session of its own."""
    root = tmp_path / "board"
    root.mkdir()
    procs = []

    def start(board="virtual"):
        proc = subprocess.Popen(
            [sys.executable, "-m", "tensegrity.vboard", str(root), "--board", board],
            stdout=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        procs.append(proc)
        return proc.stdout.readline().strip(), proc

    yield root, start
    for proc in procs:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass  # a test cut its power already
        proc.wait()


def cli(*args, timeout=180):
    return subprocess.run(
        [sys.executable, "-m", "tensegrity", *args],
        capture_output=True,
        text=True,
        timeout=scaled(timeout),
    )


def board_files(root):
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in root.rglob("*")
        if p.is_file()
    }


def test_flash_copies_verifies_resets_and_checks_info(vboard, tmp_path):
    root, start = vboard
    device, _ = start()
    config = tmp_path / "cfg.json"
    config.write_text(json.dumps({"name": "bench-3"}))  # the default 50-Hz telemetry
    p = cli("flash", "--port", device, "--board", "virtual", "--config", str(config))
    assert p.returncode == 0, p.stderr
    assert "flashed: board 'bench-3'" in p.stdout and "firmware 0.1.0" in p.stdout
    for local, remote in firmware_files():
        assert (root / remote).read_bytes() == local.read_bytes(), remote
    written = json.loads((root / "strut" / "config.json").read_text())
    assert written["board"] == "virtual" and written["name"] == "bench-3"
    assert not (root / "maintenance").exists() and not (root / "strut.new").exists()
    # again, onto the running firmware with its watchdog armed: through maintenance mode
    p = cli("flash", "--port", device, "--board", "virtual", "--config", str(config))
    assert p.returncode == 0, p.stderr
    assert "asking it into maintenance mode" in p.stderr
    assert (root / "strut.old" / "app.py").exists()  # the previous firmware, kept


def test_flash_right_after_a_host_talked_and_drove_the_motors(vboard, tmp_path):
    from tensegrity.robots.strut import StrutRobot

    root, start = vboard
    device, _ = start()
    assert cli("flash", "--port", device, "--board", "virtual").returncode == 0
    robot = StrutRobot(device)  # Ctrl-C is data now: only the protocol reaches the REPL
    robot.set_speeds([1.0, 0.0, 1.0])
    robot.hold(0.3)
    robot.port.close()  # gone without a stop: the board stops by itself on link loss
    p = cli("flash", "--port", device, "--board", "virtual")
    assert p.returncode == 0, p.stderr
    assert "asking it into maintenance mode" in p.stderr


def test_a_busy_port_is_named_within_seconds(vboard):
    from tensegrity.robots.strut import StrutRobot

    root, start = vboard
    device, _ = start()
    assert cli("flash", "--port", device, "--board", "virtual").returncode == 0
    robot = StrutRobot(device)
    try:
        t0 = time.monotonic()
        p = cli("flash", "--port", device, "--board", "virtual", timeout=30)
        assert p.returncode == 1 and "is in use by pid" in p.stderr, p.stderr
        assert f"pid {os.getpid()}" in p.stderr
        assert time.monotonic() - t0 < 10
    finally:
        robot.close()


def test_a_device_that_is_not_micropython_is_named_within_seconds(tmp_path):
    from tests.host.fake_qik import FakeQik

    fake = FakeQik()  # a serial device that answers neither the protocol nor a REPL
    try:
        t0 = time.monotonic()
        p = cli("flash", "--port", fake.device_path, "--board", "virtual", timeout=60)
        assert p.returncode == 1 and "no MicroPython at" in p.stderr, p.stderr
        assert time.monotonic() - t0 < 15
    finally:
        fake.close()
    p = cli("flash", "--port", str(tmp_path / "ttyNONE"), "--board", "virtual", timeout=30)
    assert p.returncode == 1 and "no serial port" in p.stderr


def test_bad_board_config_is_refused_before_anything_is_copied(tmp_path):
    with pytest.raises(FlashError, match="board must be one of"):
        board_config("arduino", None)
    bad = tmp_path / "cfg.json"
    bad.write_text(json.dumps({"telemetry_hz": 2000}))
    with pytest.raises(FlashError, match="telemetry_hz must be an integer in 0..500"):
        board_config("tinypico", bad)
    p = cli("flash", "--port", "/dev/nonexistent", "--board", "virtual", "--config", str(bad))
    assert p.returncode == 1 and "telemetry_hz" in p.stderr


def test_firmware_ships_in_the_package():
    files = dict((remote, local) for local, remote in firmware_files())
    assert {
        "main.py",
        "boot.py",
        "strut/app.py",
        "strut/codec.py",
        "strut/schema.py",
        "strut/startup.py",
    } <= set(files)
    assert "strut/__init__.py" not in files


def test_flash_precompiled_with_mpy_cross(vboard, tmp_path):
    root, start = vboard
    device, _ = start()
    assert cli("flash", "--port", device, "--board", "virtual").returncode == 0
    p = cli("flash", "--port", device, "--board", "virtual", "--mpy")
    assert p.returncode == 0, p.stderr
    assert "firmware 0.1.0" in p.stdout
    strut = sorted(f.name for f in (root / "strut").iterdir())
    assert "app.mpy" in strut and "codec.mpy" in strut and "startup.mpy" in strut
    assert not [f for f in strut if f.endswith(".py")]
    assert (root / "main.py").exists()


def test_a_refused_mpy_flash_leaves_the_board_running_its_firmware(vboard, tmp_path):
    # 20.4: maintenance mode was entered before the target check, and stayed: the firmware
    # did not run again until a plain flash
    root, start = vboard
    device, _ = start()
    assert cli("flash", "--port", device, "--board", "virtual").returncode == 0
    before = board_files(root)
    p = cli("flash", "--port", device, "--board", "tinypico", "--mpy")  # an x64 MicroPython
    assert p.returncode == 1 and "is --board right?" in p.stderr, p.stderr
    assert "nothing was copied" in p.stderr
    from tensegrity.flash import check_info

    info = check_info(device)  # the firmware answers again, as before the attempt
    assert info["fw_major"] == 0
    assert not (root / "maintenance").exists()
    after = board_files(root)
    floor = ("tensegrity.ctr", "tensegrity.ctr.b")  # the board's own writes (SPEC.md 7)
    assert {k: v for k, v in after.items() if k not in floor} == {
        k: v for k, v in before.items() if k not in floor
    }


def test_an_interrupted_update_leaves_the_old_firmware_whole(vboard, tmp_path):
    root, start = vboard
    device, proc = start()
    assert cli("flash", "--port", device, "--board", "virtual").returncode == 0
    before = {k: v for k, v in board_files(root).items() if k.startswith("strut/")}
    flashing = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tensegrity",
            "flash",
            "--port",
            device,
            "--board",
            "virtual",
            "--mpy",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list((root / "strut.new").glob("*.mpy"))) < 3:
        time.sleep(0.01)
    flashing.kill()  # the laptop dies half-way through the copy
    flashing.wait()
    os.killpg(proc.pid, signal.SIGKILL)  # and the board loses power
    proc.wait()
    after = {k: v for k, v in board_files(root).items() if k.startswith("strut/")}
    assert after == before  # nothing of the new firmware in strut/
    device, _ = start()  # power again: the board waits in maintenance mode, firmware whole
    p = cli("flash", "--port", device, "--board", "virtual", "--mpy")
    assert p.returncode == 0, p.stderr


def test_boot_completes_a_switch_that_a_power_cut_interrupted(vboard, tmp_path):
    import shutil

    root, start = vboard
    device, proc = start()
    assert cli("flash", "--port", device, "--board", "virtual").returncode == 0
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    # the state between the switch's two renames: strut.old, a complete strut.new, no strut
    shutil.copytree(root / "strut", root / "strut.new")
    (root / "strut.new" / "MANIFEST").write_text("{}")
    (root / "strut").rename(root / "strut.old")
    device, _ = start()
    from tensegrity.flash import check_info

    assert check_info(device)["fw_major"] == 0
    assert (root / "strut" / "app.py").exists() and not (root / "strut.new").exists()


def test_a_micropython_too_old_for_the_mpy_files_is_named():
    from tests.firmware.old_micropython import OldMicroPython

    old = OldMicroPython()
    try:
        p = cli("flash", "--port", old.device, "--board", "tinypico", "--mpy", timeout=60)
        assert p.returncode == 1, p.stderr
        assert "reads .mpy v6.1, but mpy-cross makes v6.3" in p.stderr
        assert "update MicroPython" in p.stderr
    finally:
        old.close()


@pytest.mark.parametrize("march", ["xtensawin", "armv6m", "armv7emsp", "x64"])
def test_every_firmware_module_builds_with_mpy_cross(march, tmp_path):
    # the viper and native code must compile for each target: an ESP32, an RP2040, a Cortex-M4F
    for local, remote in firmware_files():
        out = tmp_path / (Path(remote).stem + ".mpy")
        p = subprocess.run(
            [sys.executable, "-m", "mpy_cross", f"-march={march}", "-o", str(out), str(local)],
            capture_output=True,
            text=True,
        )
        assert p.returncode == 0, (remote, p.stderr)
        assert out.read_bytes()[:2] == b"M\x06"


def test_flash_over_usb_while_a_host_drives_it_over_wifi(vboard, tmp_path):
    # a Wi-Fi board: the host keeps it busy over TCP, flash reaches its REPL over USB
    from tensegrity.robots.strut import StrutRobot

    from tests.firmware.virtual import free_port, make_root, wait_for_tcp

    root, start = vboard
    port = free_port()
    wifi = {"link": "tcp", "tcp_port": port, "tcp_host": "127.0.0.1", "wifi_ssid": "lab"}
    make_root(root, "tinypico", **wifi)
    device, _ = start("tinypico")
    deadline = time.monotonic() + scaled(10)
    while time.monotonic() < deadline:
        try:
            robot = StrutRobot(f"socket://127.0.0.1:{port}")
            break
        except Exception:
            time.sleep(0.1)
    robot.set_speeds([0.9, 0.1, 0.9])
    config = tmp_path / "wifi.json"
    config.write_text(json.dumps(wifi))
    flashing = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tensegrity",
            "flash",
            "--port",
            device,
            "--board",
            "tinypico",
            "--config",
            str(config),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        while flashing.poll() is None:
            try:
                robot.hold(0.1)  # the host goes on until the board goes away
            except Exception:
                break
        out, err = flashing.communicate(timeout=scaled(180))
    finally:
        robot.port.close()
    assert flashing.returncode == 0, err
    assert "resetting it into maintenance mode" in err and "info check skipped" in err
    wait_for_tcp(port, type("B", (), {"console": b""})())
    again = StrutRobot(f"socket://127.0.0.1:{port}")
    assert again.info["fw_major"] == 0
    again.close()
