"""The run journal: a run directory with `run.json` and `trials.jsonl`, crash-safe and resumable.

`trials.jsonl` holds one JSON object per finished trial, appended, flushed and fsynced before the
optimiser is asked for the next gait: a run killed at any moment loses at most the trial that was
running. A half-written last line (the process died while writing it) is reported and ignored.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from . import TensegrityError

RUN_FILE = "run.json"
TRIALS_FILE = "trials.jsonl"
FORMAT = "tensegrity-run/1"
STATUSES = ("kept", "zeroed", "retried", "failed")


class JournalError(TensegrityError):
    """The run directory cannot be used as asked (missing, corrupt, already there)."""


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
    def from_dict(cls, d: dict[str, Any]) -> TrialRecord:
        x = d["x"]
        if not (isinstance(x, list) and len(x) == 3):
            raise ValueError(f"x must be a list of 3 numbers, got {x!r}")
        return cls(
            index=int(d["index"]),
            trial=int(d["trial"]),
            x=(float(x[0]), float(x[1]), float(x[2])),
            speed_cm_s=_opt_float(d.get("speed_cm_s")),
            distance_cm=_opt_float(d.get("distance_cm")),
            duration_s=_opt_float(d.get("duration_s")),
            stopped_on_yaw=d.get("stopped_on_yaw"),
            status=str(d["status"]),
            wall_time=str(d["wall_time"]),
            error=d.get("error"),
        )


def _opt_float(v: Any) -> float | None:
    if v is None:
        return None
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"not a finite number: {v!r}")
    return f


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class Journal:
    """An open run directory. Use `create` for a new run, `open` to resume one."""

    def __init__(
        self, path: Path, info: dict[str, Any], records: list[TrialRecord], warnings: list[str]
    ) -> None:
        self.path = path
        self.info = info
        self.records = records
        self.warnings = warnings

    @classmethod
    def create(cls, path: str | os.PathLike[str], info: dict[str, Any]) -> Journal:
        p = Path(path)
        if (p / TRIALS_FILE).exists() or (p / RUN_FILE).exists():
            raise JournalError(f"{p} already holds a run; resume it with --resume {p}")
        p.mkdir(parents=True, exist_ok=True)
        info = {"format": FORMAT, **info}
        tmp = p / (RUN_FILE + ".tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(info, f, indent=2, allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p / RUN_FILE)
        (p / TRIALS_FILE).touch()
        _fsync_dir(p)
        return cls(p, info, [], [])

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Journal:
        p = Path(path)
        run_file = p / RUN_FILE
        if not run_file.is_file():
            raise JournalError(f"{p} is not a run directory: {RUN_FILE} is missing")
        try:
            info = json.loads(run_file.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise JournalError(f"{run_file} cannot be read: {e}") from e
        if info.get("format") != FORMAT:
            raise JournalError(f"{run_file}: format {info.get('format')!r}, expected {FORMAT!r}")
        records, warnings, good_bytes = _read_trials(p / TRIALS_FILE)
        trials = p / TRIALS_FILE
        if trials.exists() and trials.stat().st_size != good_bytes:
            # drop the torn tail so that the next append starts a clean line
            with open(trials, "r+b") as f:
                f.truncate(good_bytes)
                f.flush()
                os.fsync(f.fileno())
        return cls(p, info, records, warnings)

    def append(self, record: TrialRecord) -> None:
        if record.index != len(self.records):
            raise JournalError(f"record index {record.index}, expected {len(self.records)}")
        line = record.to_json() + "\n"
        with open(self.path / TRIALS_FILE, "a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self.records.append(record)


def _read_trials(path: Path) -> tuple[list[TrialRecord], list[str], int]:
    """Records, warnings, and the byte length of the good part of the file."""
    if not path.exists():
        return [], [], 0
    data = path.read_bytes()
    records: list[TrialRecord] = []
    warnings: list[str] = []
    offset = 0
    lines = data.split(b"\n")
    for number, raw in enumerate(lines, start=1):
        is_last = number == len(lines)
        if is_last and raw == b"":
            break
        try:
            d = json.loads(raw.decode("utf-8"))
            record = TrialRecord.from_dict(d)
            if is_last:
                raise ValueError("no newline at the end")
            if record.index != len(records):
                raise ValueError(f"index {record.index}, expected {len(records)}")
        except (ValueError, KeyError, TypeError, UnicodeDecodeError, JournalError) as e:
            if is_last:
                warnings.append(
                    f"{path}: line {number} is incomplete ({e}); the run was interrupted while "
                    "writing it; it is ignored and that trial will be run again"
                )
                break
            raise JournalError(f"{path}: line {number} is corrupt: {e}") from e
        records.append(record)
        offset += len(raw) + 1
    return records, warnings, offset
