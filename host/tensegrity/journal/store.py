"""The open, locked run directory: create a new run, open one to resume it, append trials."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from .files import DirectoryLock, file_in_the_way, fsync_dir, write_json_atomic
from .reading import Reading, read_info, read_trials, repair_hint
from .records import (
    FORMAT,
    RUN_FILE,
    START_FILES,
    TORN_FILE,
    TRIALS_FILE,
    JournalBusy,
    JournalError,
    TrialRecord,
    settings_digest,
)


class Journal:
    """An open, locked run directory. Use `create` for a new run, `open` to resume one."""

    def __init__(
        self,
        path: Path,
        info: dict[str, Any],
        records: list[TrialRecord],
        warnings: list[str],
        lock: DirectoryLock | None = None,
    ) -> None:
        self.path = path
        self.info = info
        self.records = records
        self.warnings = warnings
        self._lock = lock

    # life cycle
    @classmethod
    def create(cls, path: str | os.PathLike[str], info: dict[str, Any]) -> Journal:
        p = Path(path)
        _check_new_run_dir(p)
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise JournalError(f"cannot create the run directory {p}: {e.strerror or e}") from None
        lock = DirectoryLock(p)
        lock.acquire()
        try:
            if (p / RUN_FILE).exists() or (p / TRIALS_FILE).exists():
                raise JournalError(f"{p} already holds a run; resume it with --resume {p}")
            info = {"format": FORMAT, **info}
            info["digest"] = settings_digest(info)
            write_json_atomic(p / RUN_FILE, info)
            (p / TRIALS_FILE).touch()
            fsync_dir(p)
        except OSError as e:
            lock.release()
            raise JournalError(f"cannot write the run directory {p}: {e.strerror or e}") from None
        except BaseException:
            lock.release()
            raise
        return cls(p, info, [], [], lock)

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Journal:
        p = Path(path)
        info = read_info(p)
        trials = p / TRIALS_FILE
        if not os.access(p, os.W_OK | os.X_OK) or (
            trials.exists() and not os.access(trials, os.W_OK)
        ):
            raise JournalError(
                f"{p} cannot be written (permission denied): a run continues in its own "
                "directory; copy it somewhere writable and resume the copy"
            )
        lock = DirectoryLock(p)
        lock.acquire()
        try:
            reading = read_trials(p / TRIALS_FILE)
            fatal = [q for q in reading.problems if q.fatal]
            if fatal:
                first = fatal[0]
                more = f" (and {len(fatal) - 1} more)" if len(fatal) > 1 else ""
                raise JournalError(
                    f"{p / TRIALS_FILE}: {first}{more}; the run cannot resume until this is "
                    f"fixed: {repair_hint(p)}"
                )
            warnings = [f"{p / TRIALS_FILE}: {q}" for q in reading.problems]
            _mend_tail(p / TRIALS_FILE, reading)
        except BaseException:
            lock.release()
            raise
        return cls(p, info, reading.records, warnings, lock)

    def close(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # writing
    def append(self, record: TrialRecord) -> None:
        if record.index != len(self.records):
            raise JournalError(f"record index {record.index}, expected {len(self.records)}")
        line = record.to_json() + "\n"
        with open(self.path / TRIALS_FILE, "a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self.records.append(record)

    def update_info(self, **changes: Any) -> None:
        """Rewrite run.json with top-level keys changed (atomically; the digest is kept)."""
        self.info = {**self.info, **changes}
        write_json_atomic(self.path / RUN_FILE, self.info)

    def write_json(self, name: str, data: Any) -> Path:
        """Another JSON file of this run (a summary, a re-measurement), written atomically."""
        path = self.path / name
        write_json_atomic(path, data)
        return path


def _check_new_run_dir(p: Path) -> None:
    """A clear error unless p can become a new run directory."""
    why = file_in_the_way(p)
    if why is not None:
        raise JournalError(f"cannot create the run directory {p}: {why}")
    if p.is_dir():
        if (p / RUN_FILE).exists() or (p / TRIALS_FILE).exists():
            holder = DirectoryLock.holder(p)
            if holder is not None:
                raise JournalBusy(
                    f"{p} holds a run that another tensegrity process is running ({holder}); "
                    "give --out a new directory, or wait for it to finish",
                    holder,
                )
            raise JournalError(f"{p} already holds a run; resume it with --resume {p}")
        try:
            others = sorted(e.name for e in p.iterdir() if e.name not in START_FILES)
        except OSError as e:
            raise JournalError(f"cannot read {p}: {e.strerror or e}") from None
        if others:
            shown = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
            raise JournalError(
                f"{p} exists and is not a run directory (it holds {shown}); give --out a new "
                "or empty directory"
            )


def _mend_tail(path: Path, reading: Reading) -> None:
    """Set a torn last line aside and give a valid last line its newline (we hold the lock)."""
    if reading.torn:
        with open(path.with_name(TORN_FILE), "ab") as f:
            f.write(reading.torn + b"\n")
            f.flush()
            os.fsync(f.fileno())
        with open(path, "r+b") as f:
            f.truncate(reading.keep_bytes)
            f.flush()
            os.fsync(f.fileno())
    elif reading.needs_newline:
        with open(path, "ab") as f:
            f.write(b"\n")
            f.flush()
            os.fsync(f.fileno())
