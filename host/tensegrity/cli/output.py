"""What the commands print: numbers, durations, messages on stderr, and the one progress bar."""

from __future__ import annotations

import sys
import time


def num(value: float, digits: int) -> str:
    """value with `digits` decimals, never '-0.000'."""
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    if seconds < 60:
        return f"{seconds}s"
    minutes, s = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes}m{s:02d}s"
    hours, m = divmod(minutes, 60)
    return f"{hours}h{m:02d}m"


def say(*parts: object) -> None:
    print(*parts, file=sys.stderr, flush=True)


class Progress:
    """One progress line: `prefix`, a bar of done over total, `suffix`, the time elapsed and an
    estimate of the time left. On a terminal it redraws one line; in a log it writes a line
    at most every `log_every_s` seconds (and at the end); nothing at all when quiet."""

    def __init__(
        self,
        total: int,
        done: int | None = 0,
        width: int = 20,
        stream=None,
        quiet: bool = False,
        log_every_s: float = 0.0,
    ) -> None:
        self.total, self.width, self.quiet = total, width, quiet
        self.stream = sys.stderr if stream is None else stream
        self.tty = self.stream.isatty()
        self.log_every_s = log_every_s
        self.first = done
        self.t0 = time.monotonic()
        self.last_line = -float("inf")

    def update(
        self, done: int, total: int | None = None, prefix: str = "", suffix: str = ""
    ) -> None:
        if total is not None:
            self.total = total
        if self.quiet:
            return
        if self.first is None:
            self.first = done
        now = time.monotonic()
        if not self.tty and now - self.last_line < self.log_every_s and done < self.total:
            return
        self.last_line = now
        elapsed = now - self.t0
        new = done - self.first
        left = "?" if new <= 0 else duration(elapsed / new * (self.total - done))
        filled = int(self.width * done / max(self.total, 1))
        bar = "#" * filled + "." * (self.width - filled)
        line = f"{prefix}[{bar}]{suffix}  {duration(elapsed)} elapsed, {left} left"
        self.stream.write(("\r" + line + "\x1b[K") if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()
