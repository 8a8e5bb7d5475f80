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
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from . import TensegrityError, __version__
from .journal import Journal, JournalError, TrialRecord
from .learn import ALGORITHMS, MAXIMISER_NAMES, get_profile, make_optimizer
from .learn.optimizer import BayesOpt, RandomSearch, Recommendation, recommend
from .rigs import open_trials
from .robots import parse_robot_spec
from .trial import TrialError, TrialResult, TrialSource

PRIOR_FILE = "prior.json"


def load_run_prior(path: str | Path):
    """The prior a run was started with (prior.json), or None: the corners or no prior."""
    from .learn.priors import load_map

    p = Path(path) / PRIOR_FILE
    return load_map(p) if p.exists() else None


#: re-measurements of the recommended gait use attempt numbers from here on: fresh noise,
#: never the noise of a learning trial
REMEASURE_ATTEMPT_BASE = 1_000_000

MAX_CONSECUTIVE_FAILURES = 5


@dataclass(frozen=True)
class RunSettings:
    robot: str
    algorithm: str = "bo-prior"
    profile: str = "paper"
    maximiser: str | None = None
    trials: int = 30
    seed: int = 0
    #: bo-prior's prior: None or "corners" (the paper's), "sim:VARIANT[@MODEL]" (the
    #: simulated robot's map) or a map file; prior_from: an earlier run's directory
    prior: str | None = None
    prior_from: str | None = None

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(
                f"algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}"
            )
        get_profile(self.profile)
        parse_robot_spec(self.robot)
        if self.maximiser is not None and self.maximiser not in MAXIMISER_NAMES:
            raise ValueError(
                f"maximiser must be one of {', '.join(MAXIMISER_NAMES)}, got {self.maximiser!r}"
            )
        if not isinstance(self.trials, int) or self.trials < 1:
            raise ValueError(f"trials must be an integer >= 1, got {self.trials!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        if (self.prior is not None or self.prior_from) and self.algorithm != "bo-prior":
            raise ValueError(
                f"a prior (--prior, --prior-from) needs --algorithm bo-prior; {self.algorithm} "
                "uses none"
            )
        if self.prior is not None and self.prior_from is not None:
            raise ValueError("give --prior or --prior-from, not both")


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
    """What the run's results may depend on: this package, its libraries, the protocol and the
    firmware it speaks to, the simulator."""
    from tensegrity_firmware.strut.version import VERSION as FIRMWARE
    from tensegrity_protocol.schema import VERSION as PROTOCOL

    out = {"tensegrity": __version__, "python": platform.python_version()}
    for package in ("numpy", "scipy", "cma", "mujoco"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    out["protocol"] = str(PROTOCOL)
    out["firmware"] = ".".join(str(v) for v in FIRMWARE)
    return out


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
        self.prior = load_run_prior(journal.path)
        self.optimizer = make_optimizer(
            settings.algorithm,
            get_profile(settings.profile),
            settings.seed,
            settings.maximiser,
            prior_mean=None
            if self.prior is None
            else self.prior.mean(get_profile(settings.profile)),
        )
        for record in journal.records:
            self.optimizer.tell(np.array(record.x), record.told)
        #: seconds spent choosing gaits, running trials and journaling them, in this process
        self.timings = {"suggest": 0.0, "trial": 0.0, "journal": 0.0}

    @classmethod
    def start(
        cls,
        out: str | Path,
        settings: RunSettings,
        source: TrialSource | None = None,
        operator: Operator | None = None,
    ) -> LearningRun:
        optimizer_profile = get_profile(settings.profile)
        source = source or open_trials(settings.robot, settings.seed)
        info = {
            "created": _now(),
            "settings": asdict(settings),
            "profile": optimizer_profile.to_dict(),
            "maximiser": settings.maximiser or optimizer_profile.maximiser,
            "versions": versions(),
        }
        describe = getattr(source, "describe", None)
        if describe is not None:
            info["sim"] = describe()
        try:
            from .learn.priors import resolve

            prior = resolve(settings.prior, settings.prior_from)
            if prior is not None:
                info["prior"] = {"source": prior.source, "gaits": len(prior.X)}
            journal = Journal.create(out, info)
            if prior is not None:
                # the prior's data go with the run: a resumed run needs neither the map's
                # cache nor the earlier run
                journal.write_json(PRIOR_FILE, prior.to_dict())
        except BaseException:
            source.close()
            raise
        return cls(journal, settings, source, operator)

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
            try:
                settings = RunSettings(**journal.info["settings"])
            except (KeyError, TypeError, ValueError) as e:
                raise JournalError(f"{path}/run.json has unusable settings: {e}") from e
            done = sum(r.value is not None for r in journal.records)
            if trials is not None and trials < done:
                raise TensegrityError(
                    f"--trials {trials}: {path} has {done} trials done already; a run can be "
                    "extended, not shortened (its trials are in trials.jsonl)"
                )
            if trials is not None and trials != settings.trials:
                settings = RunSettings(**{**asdict(settings), "trials": trials})
                # the new target is the run's from now on: a plain --resume keeps it
                journal.update_info(settings=asdict(settings))
            recorded = journal.info.get("sim")
            # a run recorded before the simulator had models ran model v1
            model = None if recorded is None else recorded.get("model", "v1")
            source = source or open_trials(settings.robot, settings.seed, model)
            describe = getattr(source, "describe", None)
            if (
                describe is not None
                and recorded is not None
                and _strip_model(describe()) != _strip_model(recorded)
            ):
                source.close()
                raise JournalError(
                    f"{path} was run with another simulator model or parameters than this "
                    "installation's; resuming would mix two models in one run"
                )
        except BaseException:
            journal.close()
            raise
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
        """The best single trial (gait, speed): the maximum of noisy samples."""
        return self.optimizer.best()

    def recommendation(self) -> Recommendation | None:
        """The gait the model believes best among those tried, with its estimate there."""
        return recommend(self.optimizer, get_profile(self.settings.profile))

    def remeasure(self, x: np.ndarray, times: int) -> list[float]:
        """Speeds of gait x re-run `times` on fresh noise (attempts the learning never used).

        Only for sources that are not hardware (a real robot would need its operator)."""
        if times < 0:
            raise ValueError(f"times must be >= 0, got {times!r}")
        kind, _ = parse_robot_spec(self.settings.robot)
        if kind == "toml":
            raise TensegrityError(
                "re-measuring runs extra trials; on a real robot use tensegrity drive instead"
            )
        out = []
        for k in range(times):
            out.append(self.source.run(np.asarray(x, float), REMEASURE_ATTEMPT_BASE + k).speed_cm_s)
        return out

    def close(self) -> None:
        """Close the trial source and release the run directory."""
        try:
            self.source.close()
        finally:
            self.journal.close()

    def step(self) -> TrialRecord:
        """Run one attempt and journal it."""
        import time

        opt: BayesOpt | RandomSearch = self.optimizer
        t0 = time.perf_counter()
        x = opt.ask()
        t1 = time.perf_counter()
        self.timings["suggest"] += t1 - t0
        trial = opt.n_observations
        index = len(self.journal.records)
        self.operator.before_trial(trial, x)
        t1 = time.perf_counter()
        try:
            result = self.source.run(x, index)
        except TrialError as e:
            record = TrialRecord(
                index, trial, _xt(x), None, None, None, None, "failed", _now(), error=str(e)
            )
        else:
            status = self.operator.after_trial(trial, x, result)
            error = None
            if status == "kept" and opt.will_hold(x, result.speed_cm_s):
                # far above every earlier trial: a tracker that jumped, a unit mistake, or
                # a narrow peak; not data until its re-run agrees
                status = "suspect"
                top = float(opt.y.max())
                error = (
                    f"{result.speed_cm_s:.4g} cm/s is far above every earlier trial (best "
                    f"{top:.4g}): held back, and the gait re-run"
                )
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
                error=error,
                distance_sd_cm=result.distance_sd_cm,
                turn_rad=result.turn_rad,
            )
        t2 = time.perf_counter()
        self.timings["trial"] += t2 - t1
        self.journal.append(record)
        t3 = time.perf_counter()
        self.timings["journal"] += t3 - t2
        opt.tell(x, record.told)
        self.timings["suggest"] += time.perf_counter() - t3
        return record

    def run(self, on_record: Callable[[TrialRecord], Any] | None = None) -> None:
        """Attempts until `settings.trials` trials are data; on an error the source is closed
        (its motors stopped). The journal stays open and locked until `close`."""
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
        except BaseException as e:
            try:
                self.source.close()
            except Exception as e2:  # noqa: BLE001 - a board that died cannot stop: say both
                e.add_note(f"closing the robot afterwards failed too: {e2}")
            raise


def _strip_model(sim: dict[str, Any]) -> dict[str, Any]:
    """A sim record without its model name (runs before models existed did not record it)."""
    return {k: v for k, v in sim.items() if k != "model"}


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
