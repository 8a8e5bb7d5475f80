"""A journal's records: one trial per line of trials.jsonl, checked field by field, and the
file names and errors of a run directory."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from typing import Any

from .. import TensegrityError

RUN_FILE = "run.json"


TRIALS_FILE = "trials.jsonl"


LOCK_FILE = ".lock"


TORN_FILE = "trials.jsonl.torn"


REJECTED_FILE = "trials.rejected.jsonl"


FORMAT = "tensegrity-run/1"


#: what became of an attempt: kept (data), zeroed (data: 0), retried or failed (not data), or
#: suspect: measured far above every earlier trial, held back and its gait re-run (not data;
#: its speed is kept in the journal, and the optimiser decides with its re-run)
STATUSES = ("kept", "zeroed", "retried", "failed", "suspect")


#: files a run directory may hold before its run.json exists (a start that was interrupted)
START_FILES = {LOCK_FILE, RUN_FILE + ".tmp"}


_REQUIRED = ("index", "trial", "x", "status", "wall_time")


_OPTIONAL = (
    "speed_cm_s",
    "distance_cm",
    "duration_s",
    "stopped_on_yaw",
    "error",
    "distance_sd_cm",
    "turn_rad",
)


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
    #: one sd of the distance, where the tracker says its doubt (the camera); else None
    distance_sd_cm: float | None = None
    #: the turn from start to stop (rad), where the tracker measures the yaw; else None
    turn_rad: float | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise JournalError(f"status must be one of {', '.join(STATUSES)}, got {self.status!r}")
        if self.status == "kept" and self.speed_cm_s is None:
            raise JournalError("status 'kept' needs a speed_cm_s (a kept trial is data)")
        if self.status == "suspect" and self.speed_cm_s is None:
            raise JournalError("status 'suspect' needs the speed_cm_s that was held back")

    @property
    def told(self) -> float | None:
        """What the optimiser is told on replay: the value, or a suspect's held speed (the
        optimiser holds it back again, and decides with the re-run as it did)."""
        return self.speed_cm_s if self.status == "suspect" else self.value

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
        for key in ("distance_sd_cm", "turn_rad"):
            if d[key] is None:
                del d[key]  # not measured by this tracker: the line as it always was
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
                distance_sd_cm=_opt_number("distance_sd_cm", d.get("distance_sd_cm")),
                turn_rad=_opt_number("turn_rad", d.get("turn_rad")),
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
