"""firmware/main.py itself on the strict virtual board, over its USB serial (a pty)."""

import json

import serial
from tensegrity.link.codec import StreamDecoder, encode
from tensegrity.vboard import VirtualBoard

from tests.firmware.virtual import make_root
from tests.timing import scaled


def read_messages(port, dec, n, timeout_s=5.0):
    import time

    msgs = []
    deadline = time.monotonic() + scaled(timeout_s)
    while len(msgs) < n and time.monotonic() < deadline:
        msgs += dec.feed(port.read(4096))
    return msgs


def test_main_answers_over_usb(tmp_path):
    root = make_root(tmp_path / "board", telemetry_hz=0, name="bench")
    with VirtualBoard(root) as board:
        port = serial.serial_for_url(board.device, baudrate=115200, timeout=0.05)
        port.write(
            b"\x00"
            + encode("get_info", 0)
            + encode("set_speeds", 1, m1=0.5, m2=0.0, m3=0.0, ttl_ms=0)
            + encode("stop", 2)
        )
        dec = StreamDecoder()
        msgs = read_messages(port, dec, 5)
        port.close()
    names = [m.name for m in msgs]
    assert names[:5] == ["info", "identity", "ack", "ack", "ack"], (names, board.console[-500:])
    assert msgs[0].fields()["board"] == "bench"
    assert msgs[1].fields()["signing"] == 0  # no key on this board: 1.0's unsigned commands
    assert [m.fields()["acked_seq"] for m in msgs[2:5]] == [0, 1, 2]


def test_bad_config_is_refused_with_the_key_named(tmp_path):
    root = make_root(tmp_path / "board")
    cfg = json.loads((root / "strut" / "config.json").read_text())
    cfg["telemetry_hz"] = 900
    (root / "strut" / "config.json").write_text(json.dumps(cfg))
    import time

    with VirtualBoard(root) as board:
        deadline = time.monotonic() + scaled(10)
        while b"cannot start" not in board.console and time.monotonic() < deadline:
            time.sleep(0.05)
        text = board.console.decode(errors="replace")
        why = (root / "strut.err").read_text()
    assert "telemetry_hz must be an integer in 0..500, got 900" in text
    # not the REPL, silent on its link: a board that cannot start says why and stays safe
    assert "telemetry_hz must be an integer in 0..500, got 900" in why
    assert not any(board.energised())
