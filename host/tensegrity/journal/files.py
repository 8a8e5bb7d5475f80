"""A run directory's files on disk: atomic JSON writes, the exclusive lock with its holder,
and new directories made atomically."""

from __future__ import annotations

import datetime as _dt
import json
import os
import socket
from pathlib import Path
from typing import Any

from .records import LOCK_FILE, JournalBusy, JournalError


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, allow_nan=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)


class DirectoryLock:
    """An exclusive advisory lock on DIR/.lock, with who holds it written inside."""

    def __init__(self, directory: Path) -> None:
        self.path = directory / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - no advisory locks (Windows): single user
            return
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _read_holder(fd)
            os.close(fd)
            raise JournalBusy(
                f"{self.path.parent} is in use by another tensegrity process ({holder}); "
                "wait for it to finish or stop it first",
                holder,
            ) from None
        os.ftruncate(fd, 0)
        who = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "since": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        }
        os.write(fd, (json.dumps(who) + "\n").encode())
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    @staticmethod
    def holder(directory: Path) -> str | None:
        """Who holds DIR's lock now ("pid N on HOST, since ..."), or None if nobody does."""
        try:
            import fcntl
        except ImportError:  # pragma: no cover - no advisory locks (Windows)
            return None
        try:
            fd = os.open(directory / LOCK_FILE, os.O_RDONLY)
        except OSError:
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return _read_holder(fd)
        finally:
            os.close(fd)
        return None


def file_in_the_way(p: Path) -> str | None:
    """Why p cannot become a directory (it, or a folder above it, is a file), or None."""
    for parent in [p, *p.parents]:
        try:
            exists, is_dir = parent.exists(), parent.is_dir()
        except PermissionError:  # a folder above it that may not be looked into
            return f"{parent.parent} cannot be looked into (permission denied)"
        if exists and not is_dir:
            return "it is a file" if parent == p else f"it is below {parent}, which is a file"
        if exists:
            return None
    return None


def new_directory(parent: str | os.PathLike[str], stem: str) -> Path:
    """A new, empty parent/stem, or parent/stem-2, -3, ... if that exists: made atomically, so
    two processes started in the same second (the stem's time stamp) never share one."""
    base = Path(parent)
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise JournalError(f"cannot create {base}: {e.strerror or e}") from None
    for k in range(1, 10_000):
        p = base / (stem if k == 1 else f"{stem}-{k}")
        try:
            p.mkdir()
        except FileExistsError:
            continue
        except OSError as e:
            raise JournalError(f"cannot create {p}: {e.strerror or e}") from None
        return p
    raise JournalError(f"{base} holds {stem} and 9,999 more like it; give --out")


def _read_holder(fd: int) -> str:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        who = json.loads(os.read(fd, 4096).decode() or "{}")
        return f"pid {who['pid']} on {who['host']}, since {who['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "pid unknown"
