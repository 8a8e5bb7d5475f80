"""How late the firmware's link-loss stop comes, on a healthy and on a stuck I2C bus.

    python benchmarks/link_loss_stop.py [--cuts 40] [--i2c-timeout-us US]

The real firmware on the strict virtual board (tensegrity.vboard): a host sends one
set_speeds and then nothing (the link cut), and the board must stop the motors within
link_timeout_ms (250 ms) of the command, and no more than 10 ms before (SPEC.md 4). The delay
is read on the board's world clock, from the motors' start (the command's receipt) to their
stop, so the transit from the host is not in it. Cuts fall at every phase of the firmware's
500-ms tries to wake a lost IMU. With --i2c-timeout-us the firmware's I2C timeout is replaced
(50000 is the MicroPython ports' default, the firmware's before it set one) for a comparison
in the same run.
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tensegrity.flash import board_config  # noqa: E402
from tensegrity.link.codec import encode  # noqa: E402
from tensegrity.vboard import VirtualBoard, install_firmware  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def connect(port: int, timeout_s: float = 60.0) -> socket.socket:
    end = time.monotonic() + timeout_s
    while True:
        try:
            return socket.create_connection(("127.0.0.1", port), timeout=2.0)
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.05)


def run(cuts: int, stuck: bool, i2c_timeout_us: int | None) -> list[float]:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "board"
        root.mkdir()
        install_firmware(root)
        port = free_port()
        cfg = board_config("virtual", None)
        cfg.update(link="tcp", tcp_host="127.0.0.1", tcp_port=port, wifi_ssid="lab")
        cfg.update(telemetry_hz=20)
        (root / "strut" / "config.json").write_text(json.dumps(cfg))
        if i2c_timeout_us is not None:
            startup = root / "strut" / "startup.py"
            text = startup.read_text()
            text, n = re.subn(r"_I2C_TIMEOUT_US = \d+", f"_I2C_TIMEOUT_US = {i2c_timeout_us}", text)
            assert n == 1, "startup.py no longer names _I2C_TIMEOUT_US"
            startup.write_text(text)
        with VirtualBoard(root) as board:
            s = connect(port)
            s.sendall(b"\x00" + encode("get_info", 0))
            time.sleep(0.3)
            board.i2c_stuck = stuck
            time.sleep(0.3)
            acted = []
            for k in range(cuts):
                t_sent = board.now()
                s.sendall(encode("set_speeds", 1 + k % 250, m1=0.6, m2=0.6, m3=0.6, ttl_ms=0))
                end = time.monotonic() + 3
                while time.monotonic() < end:
                    after = [e for e in board.events if e.t_s > t_sent]
                    on = next((i for i, e in enumerate(after) if all(e.energised)), None)
                    off = None
                    if on is not None:
                        off = next((e.t_s for e in after[on:] if not any(e.energised)), None)
                    if off is not None:
                        acted.append((off - after[on].t_s) * 1000)
                        break
                    time.sleep(0.01)
                else:
                    raise RuntimeError("the motors did not start and stop within 3 s")
                try:
                    s.recv(65536)
                except OSError:
                    pass
                time.sleep(0.05 + (0.5 / cuts) * k)
            s.close()
    return acted


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cuts", type=int, default=40)
    ap.add_argument("--i2c-timeout-us", type=int, default=50000, help="the comparison's")
    args = ap.parse_args()
    print(f"{args.cuts} cuts each; delay from the motors' start to their stop, ms (limit 250)")
    print(f"{'bus':<8} {'I2C timeout':<22} {'min':>7} {'median':>7} {'p90':>7} {'max':>7} late")
    for stuck in (False, True):
        for timeout, label in ((None, "the firmware's"), (args.i2c_timeout_us, "")):
            acted = sorted(run(args.cuts, stuck, timeout))
            name = label or f"{timeout} us"
            p90 = acted[int(0.9 * (len(acted) - 1))]
            late = sum(a > 250 for a in acted)
            print(
                f"{'stuck' if stuck else 'healthy':<8} {name:<22} {acted[0]:7.1f} "
                f"{statistics.median(acted):7.1f} {p90:7.1f} {acted[-1]:7.1f} {late}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
