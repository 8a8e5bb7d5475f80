"""Start the real firmware app on the MicroPython unix port behind a TCP port, for host tests."""

import os
import socket
import subprocess
from contextlib import contextmanager
from pathlib import Path

from tests.protocol.conftest import micropython_command

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def virtual_board():
    """Yields the TCP port of a running virtual board; kills it on exit."""
    port = free_port()
    env = {
        **os.environ,
        "MICROPYPATH": f".frozen:{HERE}:{ROOT / 'firmware' / 'strut'}:{ROOT / 'protocol'}",
    }
    proc = subprocess.Popen(
        [micropython_command(), str(HERE / "virtual_board.py"), str(port)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        line = proc.stdout.readline()
        if not line.startswith("listening"):
            raise RuntimeError(f"the virtual board did not start: {line!r}")
        yield port
    finally:
        proc.kill()
        proc.wait()
