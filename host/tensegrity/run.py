"""The learning loop: ask the optimiser, run the trial, journal it, tell the optimiser.

ask -> trial -> journal.append (fsynced) -> tell, once per attempt. A retried or failed attempt
is journaled but is not data: the same gait is run again. Resuming replays the journal into a new
optimiser, which then suggests exactly what the interrupted one would have.
"""

from __future__ import annotations

import datetime as _dt
import platform
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from . import TensegrityError, __version__
from .journal import Journal, JournalError, TrialRecord
from .learn import ALGORITHMS, get_profile, make_optimizer
from .learn.acquisition import MAXIMISERS
from .learn.optimizer import BayesOpt, RandomSearch
from .trial import TrialError, TrialResult, TrialSource, open_trials

MAX_CONSECUTIVE_FAILURES = 5


@dataclass(frozen=True)
class RunSettings:
    robot: str
    algorithm: str = "bo-prior"
    profile: str = "paper"
    maximiser: str | None = None
    trials: int = 30
    seed: int = 0

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(
                f"algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}"
            )
        get_profile(self.profile)
        if self.maximiser is not None and self.maximiser not in MAXIMISERS:
            raise ValueError(
                f"maximiser must be one of {', '.join(MAXIMISERS)}, got {self.maximiser!r}"
            )
        if not isinstance(self.trials, int) or self.trials < 1:
            raise ValueError(f"trials must be an integer >= 1, got {self.trials!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")


class Operator(Protocol):
    """Decides what becomes of each trial: `kept`, `zeroed` or `retried`."""

    def before_trial(self, trial: int, x: np.ndarray) -> None: ...

    def after_trial(self, trial: int, x: np.ndarray, result: TrialResult) -> str: ...


class AutoOperator:
    """Unattended: every measured trial is kept (the simulator, a rig that resets itself)."""

    def before_trial(self, trial: int, x: np.ndarray) -> None:
        pass

    def after_trial(self, trial: int, x: np.ndarray, result: TrialResult) -> str:
        return "kept"


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


def versions() -> dict[str, str]:
    import cma
    import scipy

    return {
        "tensegrity": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "cma": cma.__version__.split()[0],
    }


class LearningRun:
    """One learning run bound to its journal. Build it with `start` or `resume`."""

    def __init__(
        self,
        journal: Journal,
        settings: RunSettings,
        source: TrialSource,
        operator: Operator | None = None,
    ) -> None:
        self.journal = journal
        self.settings = settings
        self.source = source
        self.operator = operator or AutoOperator()
        self.optimizer = make_optimizer(
            settings.algorithm, get_profile(settings.profile), settings.seed, settings.maximiser
        )
        for record in journal.records:
            self.optimizer.tell(np.array(record.x), record.value)

    @classmethod
    def start(
        cls,
        out: str | Path,
        settings: RunSettings,
        source: TrialSource | None = None,
        operator: Operator | None = None,
    ) -> LearningRun:
        source = source or open_trials(settings.robot, settings.seed)
        optimizer_profile = get_profile(settings.profile)
        info = {
            "created": _now(),
            "settings": asdict(settings),
            "profile": optimizer_profile.to_dict(),
            "maximiser": settings.maximiser or optimizer_profile.maximiser,
            "versions": versions(),
        }
        return cls(Journal.create(out, info), settings, source, operator)

    @classmethod
    def resume(
        cls,
        path: str | Path,
        trials: int | None = None,
        source: TrialSource | None = None,
        operator: Operator | None = None,
    ) -> LearningRun:
        journal = Journal.open(path)
        try:
            settings = RunSettings(**journal.info["settings"])
        except (KeyError, TypeError, ValueError) as e:
            raise JournalError(f"{path}/run.json has unusable settings: {e}") from e
        if trials is not None:
            settings = RunSettings(**{**asdict(settings), "trials": trials})
        source = source or open_trials(settings.robot, settings.seed)
        return cls(journal, settings, source, operator)

    @property
    def path(self) -> Path:
        return self.journal.path

    @property
    def n_trials_done(self) -> int:
        return self.optimizer.n_observations

    @property
    def done(self) -> bool:
        return self.n_trials_done >= self.settings.trials

    def best(self) -> tuple[np.ndarray, float] | None:
        return self.optimizer.best()

    def step(self) -> TrialRecord:
        """Run one attempt and journal it."""
        opt: BayesOpt | RandomSearch = self.optimizer
        x = opt.ask()
        trial = opt.n_observations
        index = len(self.journal.records)
        self.operator.before_trial(trial, x)
        try:
            result = self.source.run(x, index)
        except TrialError as e:
            record = TrialRecord(
                index, trial, _xt(x), None, None, None, None, "failed", _now(), error=str(e)
            )
        else:
            status = self.operator.after_trial(trial, x, result)
            record = TrialRecord(
                index,
                trial,
                _xt(x),
                result.speed_cm_s,
                result.distance_cm,
                result.duration_s,
                result.stopped_on_yaw,
                status,
                _now(),
            )
        self.journal.append(record)
        opt.tell(x, record.value)
        return record

    def run(self, on_record: Callable[[TrialRecord], Any] | None = None) -> None:
        """Attempts until `settings.trials` trials are data; the source is closed on every exit."""
        failures = 0
        try:
            while not self.done:
                record = self.step()
                if on_record is not None:
                    on_record(record)
                failures = failures + 1 if record.status == "failed" else 0
                if failures >= MAX_CONSECUTIVE_FAILURES:
                    raise TensegrityError(
                        f"{failures} trials in a row failed (last: {record.error}); stopping. "
                        f"Fix the cause, then resume with --resume {self.path}"
                    )
        finally:
            self.source.close()


def _xt(x: np.ndarray) -> tuple[float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]))


def best_so_far(records: list[TrialRecord]) -> list[float]:
    """Best told value after each data trial."""
    curve: list[float] = []
    for r in records:
        v = r.value
        if v is None:
            continue
        curve.append(v if not curve else max(curve[-1], v))
    return curve
