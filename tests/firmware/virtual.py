"""The real firmware on the strict virtual board (tensegrity.vboard), for the tests.

Every test that runs the firmware goes through here: main.py and strut/ on a board filesystem,
the virtual machine module (firmware/virtual/machine.py) and its world."""

import json
import socket
import time
from contextlib import contextmanager
from pathlib import Path

from tensegrity.flash import board_config
from tensegrity.vboard import VirtualBoard, install_firmware

from tests.timing import scaled


def wait(cond, timeout_s: float = 10.0, what: str = "condition") -> None:
    """Until cond() holds, or an AssertionError naming `what` after timeout_s (scaled)."""
    deadline = time.monotonic() + scaled(timeout_s)
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.02)
    raise AssertionError(f"{what}: not within {timeout_s} s")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_root(root: Path, board: str = "virtual", **config) -> Path:
    """A board filesystem with the firmware and its config, as tensegrity flash leaves it."""
    root.mkdir(parents=True, exist_ok=True)
    install_firmware(root)
    cfg = board_config(board, None)
    cfg.update(config)
    (root / "strut" / "config.json").write_text(json.dumps(cfg))
    return root


def wait_for_tcp(port: int, board: VirtualBoard, timeout_s: float = 30.0) -> None:
    """Until the board's firmware listens: its interpreter's start can take seconds on a busy
    machine, and the deadline only says how long a board that never listens takes to fail."""
    deadline = time.monotonic() + scaled(timeout_s)
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"the virtual board did not listen: {board.console[-500:]!r}")


@contextmanager
def virtual_board(
    tmp_path: Path | None = None,
    board: str = "virtual",
    tcp: bool = True,
    battery_v: float = 3.9,
    **config,
):
    """A running virtual board; with tcp, it listens on a free port (board.tcp_port)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp_path or tmp) / "board"
        config.setdefault("name", "virtual")
        if tcp:
            port = free_port()
            config.update(link="tcp", tcp_port=port, tcp_host="127.0.0.1", wifi_ssid="lab")
        make_root(root, board, **config)
        vb = VirtualBoard(root, battery_v=battery_v, uid=(42).to_bytes(8, "little"))
        vb.start()
        try:
            if tcp:
                vb.tcp_port = port
                wait_for_tcp(port, vb)
            yield vb
        finally:
            vb.close()
