"""A test board: the MicroPython unix port behind a pseudo-terminal, for mpremote and flash.

The unix port exits where a board would soft-reset, and has no machine.reset(); this bridge
plays the board's part: it restarts the interpreter (printing "soft reboot"), puts it back in the
raw REPL when it was in it, and on machine.reset() starts over running main.py as a board would.

    python tests/firmware/pty_board.py ROOT     prints the device path, then serves until killed
"""

from __future__ import annotations

import os
import pty
import select
import subprocess
import sys
import tty
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))
from tests.protocol.conftest import micropython_command  # noqa: E402

RESET = b"machine.reset()"


class PtyBoard:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.master, self.slave = pty.openpty()
        tty.setraw(self.slave)
        self.device = os.ttyname(self.slave)
        self.proc: subprocess.Popen | None = None
        self.child = -1
        self.raw = False
        self.seen = b""

    def _start(self, script: str | None) -> None:
        m, s = pty.openpty()
        tty.setraw(s)
        args = [micropython_command()] + ([script] if script else [])
        self.proc = subprocess.Popen(
            args,
            stdin=s,
            stdout=s,
            stderr=s,
            cwd=self.root,
            env={**os.environ, "MICROPYPATH": ".frozen"},
        )
        os.close(s)
        self.child = m
        self.running_main = script is not None

    def _restart(self, after_reset: bool) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        os.close(self.child)
        if after_reset and (self.root / "main.py").exists():
            self.raw = False
            self._start("main.py")
            return
        os.write(self.master, b"soft reboot\r\n")
        self._start(None)
        if self.raw:
            os.write(self.child, b"\x01")

    def serve(self) -> None:
        self._start("main.py" if (self.root / "main.py").exists() else None)
        while True:
            ready, _, _ = select.select([self.master, self.child], [], [], 0.05)
            if self.master in ready:
                data = os.read(self.master, 4096)
                if self.running_main and b"\x03" in data and not self._is_frames(data):
                    # Ctrl-C at a board idling in main.py: back to the REPL
                    self._restart(after_reset=False)
                    data = data.replace(b"\x03", b"")
                for b in data:
                    if b == 1:
                        self.raw = True
                    elif b == 2:
                        self.raw = False
                self.seen = (self.seen + data)[-64:]
                if RESET in self.seen:
                    self.seen = b""
                    self._restart(after_reset=True)
                    continue
                if data:
                    os.write(self.child, data)
            if self.child in ready:
                try:
                    data = os.read(self.child, 4096)
                except OSError:
                    data = b""
                if data:
                    os.write(self.master, data)
            if self.proc is not None and self.proc.poll() is not None:
                try:
                    rest = (
                        os.read(self.child, 4096)
                        if select.select([self.child], [], [], 0)[0]
                        else b""
                    )
                except OSError:
                    rest = b""
                if rest:
                    os.write(self.master, rest)
                self._restart(after_reset=self.running_main)

    @staticmethod
    def _is_frames(data: bytes) -> bool:
        """Protocol traffic (it has 0x00 delimiters) is not a keyboard interrupt."""
        return b"\x00" in data


if __name__ == "__main__":
    board = PtyBoard(Path(sys.argv[1]))
    print(board.device, flush=True)
    board.serve()
