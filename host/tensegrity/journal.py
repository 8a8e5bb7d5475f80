"""The run journal: a run directory with `run.json` and `trials.jsonl`, crash-safe and resumable.

`trials.jsonl` holds one JSON object per finished trial, appended, flushed and fsynced before the
optimiser is asked for the next gait: a run killed at any moment loses at most the trial that was
running. Reading keeps every complete, valid line (a last line that lost only its newline
included) and ignores blank lines; a half-written last line (the process died while writing it)
is set aside in `trials.jsonl.torn` with a warning. Anything else wrong is an error that names
the line and what is wrong with it; `check` lists every such problem and `repair` sets the bad
lines aside in `trials.rejected.jsonl` without dropping any valid trial.

One process at a time owns a run directory: `create` and `open` take an exclusive lock on
`DIR/.lock` (released when the journal is closed or the process dies, SIGKILL included).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import socket
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from . import TensegrityError

RUN_FILE = "run.json"
TRIALS_FILE = "trials.jsonl"
LOCK_FILE = ".lock"
TORN_FILE = "trials.jsonl.torn"
REJECTED_FILE = "trials.rejected.jsonl"
FORMAT = "tensegrity-run/1"
STATUSES = ("kept", "zeroed", "retried", "failed")
#: files a run directory may hold before its run.json exists (a start that was interrupted)
_START_FILES = {LOCK_FILE, RUN_FILE + ".tmp"}
_REQUIRED = ("index", "trial", "x", "status", "wall_time")
_OPTIONAL = ("speed_cm_s", "distance_cm", "duration_s", "stopped_on_yaw", "error")


class JournalError(TensegrityError):
    """The run directory cannot be used as asked (missing, corrupt, in use, already there)."""


class JournalBusy(JournalError):
    """Another process holds the run directory."""

    def __init__(self, message: str, holder: str = "pid unknown") -> None:
        super().__init__(message)  # args = (message,): it pickles across a process pool
        #: who holds it: "pid N on HOST, since ..."
        self.holder = holder


@dataclass(frozen=True)
class TrialRecord:
    #: attempt number in this run, 0, 1, 2... over every line of the journal
    index: int
    #: data trial this attempt belongs to (retried and failed attempts share the next one's)
    trial: int
    x: tuple[float, float, float]
    speed_cm_s: float | None
    distance_cm: float | None
    duration_s: float | None
    stopped_on_yaw: bool | None
    status: str
    wall_time: str
    error: str | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise JournalError(f"status must be one of {', '.join(STATUSES)}, got {self.status!r}")
        if self.status == "kept" and self.speed_cm_s is None:
            raise JournalError("status 'kept' needs a speed_cm_s (a kept trial is data)")

    @property
    def value(self) -> float | None:
        """What the optimiser is told: the speed if kept, 0 if zeroed, nothing otherwise."""
        if self.status == "kept":
            return self.speed_cm_s
        if self.status == "zeroed":
            return 0.0
        return None

    def to_json(self) -> str:
        d = asdict(self)
        d["x"] = list(self.x)
        return json.dumps(d, allow_nan=False, separators=(",", ":"))

    @classmethod
    def from_dict(cls, d: Any) -> TrialRecord:
        """A record from a parsed line; ValueError saying what is wrong otherwise."""
        if not isinstance(d, dict):
            raise ValueError(f"a trial is a JSON object, got {type(d).__name__}")
        missing = [k for k in _REQUIRED if k not in d]
        if missing:
            raise ValueError(f"missing field(s) {', '.join(missing)}")
        unknown = sorted(set(d) - set(_REQUIRED) - set(_OPTIONAL))
        if unknown:
            raise ValueError(f"unknown field(s) {', '.join(unknown)}")
        x = d["x"]
        if not (isinstance(x, list) and len(x) == 3):
            raise ValueError(f"x must be a list of 3 numbers, got {x!r}")
        xs = tuple(_number("x", v) for v in x)
        if not all(0.0 <= v <= 1.0 for v in xs):
            raise ValueError(f"x must lie in [0, 1]^3, got {x!r}")
        stopped = d.get("stopped_on_yaw")
        if stopped is not None and not isinstance(stopped, bool):
            raise ValueError(f"stopped_on_yaw must be true, false or null, got {stopped!r}")
        error = d.get("error")
        if error is not None and not isinstance(error, str):
            raise ValueError(f"error must be a string or null, got {error!r}")
        if not isinstance(d["status"], str):
            raise ValueError(f"status must be a string, got {d['status']!r}")
        try:
            return cls(
                index=_integer("index", d["index"]),
                trial=_integer("trial", d["trial"]),
                x=(xs[0], xs[1], xs[2]),
                speed_cm_s=_opt_number("speed_cm_s", d.get("speed_cm_s")),
                distance_cm=_opt_number("distance_cm", d.get("distance_cm")),
                duration_s=_opt_number("duration_s", d.get("duration_s")),
                stopped_on_yaw=stopped,
                status=d["status"],
                wall_time=str(d["wall_time"]),
                error=error,
            )
        except JournalError as e:
            raise ValueError(str(e)) from None


def _integer(name: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
    return v


def _number(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    return float(v)


def _opt_number(name: str, v: Any) -> float | None:
    return None if v is None else _number(name, v)


def settings_digest(info: dict[str, Any]) -> str:
    """SHA-256 of what decides a run's trials: its settings (but the trial count), profile and
    maximiser. Recorded in run.json at the start and checked on every resume."""
    settings = dict(info.get("settings") or {})
    settings.pop("trials", None)
    basis = {
        "settings": settings,
        "profile": info.get("profile"),
        "maximiser": info.get("maximiser"),
        "sim": info.get("sim"),
    }
    text = json.dumps(basis, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, allow_nan=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


class _Lock:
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


DirectoryLock = _Lock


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


@dataclass(frozen=True)
class Problem:
    """One thing wrong in trials.jsonl: the line (1-based), what is wrong, and its fix."""

    line: int
    text: str
    fatal: bool

    def __str__(self) -> str:
        return f"line {self.line}: {self.text}"


@dataclass
class _Reading:
    records: list[TrialRecord]
    problems: list[Problem]
    #: byte length of the part of the file to keep (the torn tail, if any, is after it)
    keep_bytes: int
    #: the last line is valid but lost its newline
    needs_newline: bool
    torn: bytes


def _read_lines(path: Path) -> tuple[list[tuple[int, bytes]], bool]:
    """(line number, bytes) for every line, and whether the file ends in a newline."""
    data = path.read_bytes()
    if not data:
        return [], True
    lines = data.split(b"\n")
    ends_with_newline = lines[-1] == b""
    if ends_with_newline:
        lines.pop()
    return list(enumerate(lines, start=1)), ends_with_newline


def _parse_line(raw: bytes) -> TrialRecord:
    try:
        d = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ValueError("not UTF-8 text") from None
    except ValueError as e:
        raise ValueError(f"not valid JSON ({e})") from None
    return TrialRecord.from_dict(d)


def _read_trials(path: Path) -> _Reading:
    if path.is_dir():
        raise JournalError(
            f"{path} is a directory, not the journal file; move it away (a run's trials.jsonl "
            "is a file)"
        )
    if not path.exists():
        return _Reading([], [], 0, False, b"")
    try:
        lines, ends_with_newline = _read_lines(path)
    except OSError as e:
        raise JournalError(f"{path} cannot be read: {e.strerror or e}") from e
    records: list[TrialRecord] = []
    problems: list[Problem] = []
    keep = 0
    torn = b""
    needs_newline = False
    n_data = 0
    for number, raw in lines:
        is_last = number == len(lines)
        length = len(raw) + (0 if is_last and not ends_with_newline else 1)
        if not raw.strip():
            keep += length
            continue
        try:
            record = _parse_line(raw)
        except ValueError as e:
            if is_last and not ends_with_newline:
                torn = raw
                problems.append(
                    Problem(
                        number,
                        f"incomplete ({e}): the run was interrupted while writing it; it is "
                        f"set aside in {TORN_FILE} and that trial will be run again",
                        False,
                    )
                )
                break
            problems.append(Problem(number, f"{e}: {_excerpt(raw)}", True))
            keep += length
            continue
        expected = len(records)
        copy_of = next((i for i, r in enumerate(records) if r == record), None)
        if copy_of is not None:
            problems.append(
                Problem(
                    number,
                    f"a copy of the trial of index {copy_of} (the same line twice); repair "
                    "keeps one",
                    True,
                )
            )
            keep += length
            continue
        if record.index != expected:
            again = record.index < expected
            why = (
                f"index {record.index} again (two processes wrote to this run?)"
                if again
                else f"index {record.index}, expected {expected} (a line is missing?)"
            )
            problems.append(Problem(number, why, True))
        elif record.trial != n_data:
            problems.append(
                Problem(
                    number, f"trial {record.trial}, expected {n_data} from the lines before", True
                )
            )
        records.append(record)
        if record.value is not None:
            n_data += 1
        keep += length
        if is_last and not ends_with_newline:
            needs_newline = True
    return _Reading(records, problems, keep, needs_newline, torn)


def _excerpt(raw: bytes, n: int = 60) -> str:
    text = raw.decode("utf-8", "replace")
    return repr(text if len(text) <= n else text[:n] + "...")


def _repair_hint(p: Path) -> str:
    return (
        f"`tensegrity journal check {p}` lists every problem; `tensegrity journal repair {p}` "
        f"sets the bad lines aside in {REJECTED_FILE} (no valid trial is dropped)"
    )


class Journal:
    """An open, locked run directory. Use `create` for a new run, `open` to resume one."""

    def __init__(
        self,
        path: Path,
        info: dict[str, Any],
        records: list[TrialRecord],
        warnings: list[str],
        lock: _Lock | None = None,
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
        lock = _Lock(p)
        lock.acquire()
        try:
            if (p / RUN_FILE).exists() or (p / TRIALS_FILE).exists():
                raise JournalError(f"{p} already holds a run; resume it with --resume {p}")
            info = {"format": FORMAT, **info}
            info["digest"] = settings_digest(info)
            _write_json_atomic(p / RUN_FILE, info)
            (p / TRIALS_FILE).touch()
            _fsync_dir(p)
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
        lock = _Lock(p)
        lock.acquire()
        try:
            reading = _read_trials(p / TRIALS_FILE)
            fatal = [q for q in reading.problems if q.fatal]
            if fatal:
                first = fatal[0]
                more = f" (and {len(fatal) - 1} more)" if len(fatal) > 1 else ""
                raise JournalError(
                    f"{p / TRIALS_FILE}: {first}{more}; the run cannot resume until this is "
                    f"fixed: {_repair_hint(p)}"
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
        _write_json_atomic(self.path / RUN_FILE, self.info)

    def write_json(self, name: str, data: Any) -> Path:
        """Another JSON file of this run (a summary, a re-measurement), written atomically."""
        path = self.path / name
        _write_json_atomic(path, data)
        return path


def _check_new_run_dir(p: Path) -> None:
    """A clear error unless p can become a new run directory."""
    for parent in [p, *p.parents]:
        if parent.exists() and not parent.is_dir():
            what = "is a file" if parent == p else f"is below {parent}, which is a file"
            raise JournalError(f"cannot create the run directory {p}: it {what}")
        if parent.exists():
            break
    if p.is_dir():
        if (p / RUN_FILE).exists() or (p / TRIALS_FILE).exists():
            holder = _Lock.holder(p)
            if holder is not None:
                raise JournalBusy(
                    f"{p} holds a run that another tensegrity process is running ({holder}); "
                    "give --out a new directory, or wait for it to finish",
                    holder,
                )
            raise JournalError(f"{p} already holds a run; resume it with --resume {p}")
        try:
            others = sorted(e.name for e in p.iterdir() if e.name not in _START_FILES)
        except OSError as e:
            raise JournalError(f"cannot read {p}: {e.strerror or e}") from None
        if others:
            shown = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
            raise JournalError(
                f"{p} exists and is not a run directory (it holds {shown}); give --out a new "
                "or empty directory"
            )


def _mend_tail(path: Path, reading: _Reading) -> None:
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


def read_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """run.json of a run directory, checked; JournalError saying what is wrong otherwise."""
    p = Path(path)
    run_file = p / RUN_FILE
    if not p.exists():
        raise JournalError(f"{p} is not a run directory: it does not exist ({RUN_FILE} is missing)")
    if not p.is_dir():
        raise JournalError(f"{p} is not a run directory: it is a file")
    if not run_file.is_file():
        if {e.name for e in p.iterdir()} <= _START_FILES:
            raise JournalError(
                f"{p} has no {RUN_FILE}: the run was stopped before it started, and no trial "
                f"was run; start it afresh with the command that created it (its --out {p})"
            )
        raise JournalError(f"{p} is not a run directory: {RUN_FILE} is missing")
    try:
        info = json.loads(run_file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise JournalError(f"{run_file} cannot be read: {e}") from e
    if not isinstance(info, dict):
        raise JournalError(
            f"{run_file} must hold a JSON object (a run's settings), got {type(info).__name__}"
        )
    if info.get("format") != FORMAT:
        raise JournalError(f"{run_file}: format {info.get('format')!r}, expected {FORMAT!r}")
    digest = info.get("digest")
    if digest is not None and digest != settings_digest(info):
        raise JournalError(
            f"{run_file} was edited after the run started: its settings no longer match the "
            "digest recorded with them, so resuming would not continue the same run; restore "
            "the file, or start a new run with the settings you want"
        )
    return info


# check and repair, for `tensegrity journal`
def read_records(path: str | os.PathLike[str]) -> list[TrialRecord]:
    """A run's trials, read without taking the run (another program may be running it): the
    valid lines; a torn last line is left out."""
    p = Path(path)
    read_info(p)  # a clear error if this is not a run directory
    reading = _read_trials(p / TRIALS_FILE)
    bad = [q for q in reading.problems if not reading.torn or q is not reading.problems[-1]]
    if bad:
        raise JournalError(f"{p / TRIALS_FILE}: {bad[0]}; {_repair_hint(p)}")
    return reading.records


def check(path: str | os.PathLike[str]) -> list[str]:
    """Every problem of a run directory, one line each; empty when it can be resumed as is."""
    p = Path(path)
    try:
        read_info(p)
    except JournalError as e:
        return [str(e)]
    reading = _read_trials(p / TRIALS_FILE)
    out = [str(q) for q in reading.problems]
    if reading.needs_newline:
        out.append(f"line {len(reading.records)}: valid, but the file lacks its final newline")
    return out


@dataclass(frozen=True)
class RepairReport:
    kept: int
    rejected: int
    renumbered: int
    backup: Path | None


def repair(path: str | os.PathLike[str]) -> RepairReport:
    """Keep every valid trial, renumbered in file order; set every other line aside.

    The original file is kept as trials.jsonl.bak; rejected lines go to trials.rejected.jsonl
    with their line number and the reason. Never drops a valid trial.
    """
    p = Path(path)
    read_info(p)
    lock = _Lock(p)
    lock.acquire()
    try:
        trials = p / TRIALS_FILE
        if trials.is_dir():
            raise JournalError(f"{trials} is a directory: move it away, then run repair again")
        if not trials.exists():
            trials.touch()
        lines, _ = _read_lines(trials)
        kept: list[TrialRecord] = []
        rejected: list[dict[str, Any]] = []
        renumbered = 0
        n_data = 0
        originals: dict[TrialRecord, int] = {}  # each line's record as written: its line
        for number, raw in lines:
            if not raw.strip():
                continue
            try:
                r = _parse_line(raw)
            except ValueError as e:
                rejected.append(
                    {"line": number, "reason": str(e), "text": raw.decode("utf-8", "replace")}
                )
                continue
            if r in originals:
                # the same record again, to the time stamp: one measurement written twice (a
                # copied line, a replayed write), not a second trial
                rejected.append(
                    {
                        "line": number,
                        "reason": f"a copy of line {originals[r]} (the same trial twice)",
                        "text": raw.decode("utf-8", "replace"),
                    }
                )
                continue
            originals[r] = number
            fixed = TrialRecord(**{**asdict(r), "index": len(kept), "trial": n_data})
            renumbered += fixed != r
            kept.append(fixed)
            if fixed.value is not None:
                n_data += 1
        if (
            not rejected
            and not renumbered
            and trials.read_bytes() == b"".join((r.to_json() + "\n").encode() for r in kept)
        ):
            return RepairReport(len(kept), 0, 0, None)
        backup = p / (TRIALS_FILE + ".bak")
        os.replace(trials, backup)
        tmp = p / (TRIALS_FILE + ".tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            for r in kept:
                f.write(r.to_json() + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, trials)
        if rejected:
            with open(p / REJECTED_FILE, "a", encoding="utf-8") as f:
                for r in rejected:
                    f.write(json.dumps(r) + "\n")
                f.flush()
                os.fsync(f.fileno())
        _fsync_dir(p)
        return RepairReport(len(kept), len(rejected), renumbered, backup)
    finally:
        lock.release()
