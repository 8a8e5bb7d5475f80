"""Campaigns: many learning runs, each an ordinary run directory, run by any Executor.

A campaign is a small TOML file (`campaigns/paper.toml` ships with the package):

    name = "paper"
    seed = 2018
    replicates = 20
    trials = 30
    remeasure = 5                      # re-runs of each replicate's recommended gait
    [[condition]]
    name = "bo-prior/intact"
    robot = "sim:intact"
    algorithm = "bo-prior"             # bo-prior, bo, random
    profile = "paper"                  # optional
    paper = [11.5, 8.1, 13.7]          # optional: the paper's median, 5th, 95th percentile
    [amplitude]                        # optional: strut-end amplitude of random gaits
    robots = ["sim:intact", "sim:rigid"]
    gaits = 50

Layout of a campaign directory: `campaign.json` (the campaign as run), `runs/CONDITION/repNNN/`
(a run directory each, with its journal and `summary.json`) and `amplitude/ROBOT/chunkNNN.json`.
Seeds come from the campaign seed, the condition's name and the replicate's number, so results
do not depend on the number of workers or the order jobs finish in; a finished job is never run
again, an interrupted one continues from its journal.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
import tomllib
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, Future
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .. import TensegrityError
from ..learn import ALGORITHMS, PROFILES
from ..robots import parse_robot_spec

CAMPAIGN_FILE = "campaign.json"
SUMMARY_FILE = "summary.json"
FORMAT = "tensegrity-campaign/1"
AMPLITUDE_CHUNK = 10


class CampaignError(TensegrityError):
    """A campaign file or directory cannot be used as asked."""


@dataclass(frozen=True)
class Condition:
    name: str
    robot: str
    algorithm: str = "bo-prior"
    profile: str = "paper"
    maximiser: str | None = None
    #: the paper's (median, 5th, 95th percentile) after 30 trials, in cm/s, where it has one
    paper: tuple[float, float, float] | None = None
    #: bo-prior's prior (corners, sim:VARIANT[@MODEL], a map file), or the name of another
    #: condition of the campaign whose run of the same replicate number becomes the prior
    prior: str | None = None
    prior_from: str | None = None

    @property
    def slug(self) -> str:
        return self.name.replace("/", "_").replace(" ", "_")


@dataclass(frozen=True)
class Campaign:
    name: str
    seed: int
    replicates: int
    trials: int
    conditions: tuple[Condition, ...]
    remeasure: int = 5
    amplitude_robots: tuple[str, ...] = ()
    amplitude_gaits: int = 0
    #: the paper's amplitude figures, robot -> (median, 5th, 95th) in cm
    amplitude_paper: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["conditions"] = [asdict(c) for c in self.conditions]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Campaign:
        conditions = tuple(
            Condition(**{**c, "paper": tuple(c["paper"]) if c.get("paper") else None})
            for c in d["conditions"]
        )
        return cls(
            name=d["name"],
            seed=d["seed"],
            replicates=d["replicates"],
            trials=d["trials"],
            conditions=conditions,
            remeasure=d.get("remeasure", 5),
            amplitude_robots=tuple(d.get("amplitude_robots", ())),
            amplitude_gaits=d.get("amplitude_gaits", 0),
            amplitude_paper={k: tuple(v) for k, v in d.get("amplitude_paper", {}).items()},
        )

    def with_(self, **changes: Any) -> Campaign:
        from dataclasses import replace

        return replace(self, **changes)


def _int(table: dict, key: str, default: int, low: int, where: str) -> int:
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise CampaignError(f"{where}: {key} must be an integer >= {low}, got {v!r}")
    return v


def _triple(v: Any, where: str) -> tuple[float, float, float] | None:
    if v is None:
        return None
    if not (
        isinstance(v, list)
        and len(v) == 3
        and all(isinstance(x, int | float) and math.isfinite(x) for x in v)
    ):
        raise CampaignError(f"{where}: paper must be [median, p5, p95], got {v!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def parse_campaign(data: dict[str, Any], where: str = "campaign") -> Campaign:
    """A Campaign from parsed TOML; CampaignError naming the bad key otherwise."""
    known = {"name", "seed", "replicates", "trials", "remeasure", "condition", "amplitude"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise CampaignError(f"{where}: unknown key(s) {', '.join(unknown)}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise CampaignError(f"{where}: name must be a non-empty string")
    conditions = []
    raw = data.get("condition")
    if not isinstance(raw, list) or not raw:
        raise CampaignError(f"{where}: at least one [[condition]] is needed")
    for i, c in enumerate(raw):
        w = f"{where}: condition {i + 1}"
        if not isinstance(c, dict):
            raise CampaignError(f"{w} must be a table")
        allowed = {"name", "robot", "algorithm", "profile", "maximiser", "paper", "prior"}
        allowed |= {"prior_from"}
        bad = sorted(set(c) - allowed)
        if bad:
            raise CampaignError(f"{w}: unknown key(s) {', '.join(bad)}")
        if not isinstance(c.get("name"), str) or not c["name"]:
            raise CampaignError(f"{w}: name must be a non-empty string")
        try:
            parse_robot_spec(c.get("robot", ""))
        except ValueError as e:
            raise CampaignError(f"{w} ({c['name']}): {e}") from None
        if c.get("algorithm", "bo-prior") not in ALGORITHMS:
            raise CampaignError(f"{w}: algorithm must be one of {', '.join(ALGORITHMS)}")
        if c.get("profile", "paper") not in PROFILES:
            raise CampaignError(f"{w}: profile must be one of {', '.join(PROFILES)}")
        conditions.append(
            Condition(
                name=c["name"],
                robot=c["robot"],
                algorithm=c.get("algorithm", "bo-prior"),
                profile=c.get("profile", "paper"),
                maximiser=c.get("maximiser"),
                paper=_triple(c.get("paper"), w),
                prior=c.get("prior"),
                prior_from=c.get("prior_from"),
            )
        )
        last = conditions[-1]
        if (last.prior or last.prior_from) and last.algorithm != "bo-prior":
            raise CampaignError(f"{w} ({last.name}): a prior needs algorithm bo-prior")
        if last.prior and last.prior_from:
            raise CampaignError(f"{w} ({last.name}): give prior or prior_from, not both")
    slugs = [c.slug for c in conditions]
    if len(set(slugs)) != len(slugs):
        raise CampaignError(f"{where}: condition names must differ")
    names = {c.name: c for c in conditions}
    for c in conditions:
        if c.prior_from is not None:
            source = names.get(c.prior_from)
            if source is None or source.prior_from is not None:
                raise CampaignError(
                    f"{where}: condition {c.name!r}: prior_from must name another condition "
                    f"of this campaign without a prior_from, got {c.prior_from!r}"
                )
    amplitude = data.get("amplitude", {})
    if not isinstance(amplitude, dict):
        raise CampaignError(f"{where}: [amplitude] must be a table")
    bad = sorted(set(amplitude) - {"robots", "gaits", "paper"})
    if bad:
        raise CampaignError(f"{where}: [amplitude] unknown key(s) {', '.join(bad)}")
    robots = tuple(amplitude.get("robots", ()))
    for r in robots:
        try:
            kind, _ = parse_robot_spec(r)
        except ValueError as e:
            raise CampaignError(f"{where}: [amplitude] {e}") from None
        if kind != "sim":
            raise CampaignError(f"{where}: [amplitude] needs simulated robots, got {r!r}")
    paper_amp = {}
    for robot, v in (amplitude.get("paper") or {}).items():
        paper_amp[robot] = _triple(v, f"{where}: [amplitude.paper] {robot}")
    return Campaign(
        name=name,
        seed=_int(data, "seed", 0, 0, where),
        replicates=_int(data, "replicates", 20, 1, where),
        trials=_int(data, "trials", 30, 1, where),
        conditions=tuple(conditions),
        remeasure=_int(data, "remeasure", 5, 0, where),
        amplitude_robots=robots,
        amplitude_gaits=_int(amplitude, "gaits", 50 if robots else 0, 0, f"{where}: [amplitude]"),
        amplitude_paper=paper_amp,
    )


def builtin_campaigns() -> list[str]:
    folder = resources.files("tensegrity.experiments") / "campaigns"
    return sorted(e.name[:-5] for e in folder.iterdir() if e.name.endswith(".toml"))


def load_campaign(name_or_path: str | Path) -> Campaign:
    """A built-in campaign by name (`paper`) or a TOML file."""
    text = str(name_or_path)
    if not text.endswith(".toml"):
        if text not in builtin_campaigns():
            raise CampaignError(
                f"no campaign {text!r}: built in are {', '.join(builtin_campaigns())}, or give "
                "a .toml file"
            )
        source = resources.files("tensegrity.experiments") / "campaigns" / f"{text}.toml"
        raw = source.read_text(encoding="utf-8")
    else:
        try:
            raw = Path(text).read_text(encoding="utf-8")
        except OSError as e:
            raise CampaignError(f"cannot read {text}: {e.strerror or e}") from None
    try:
        data = tomllib.loads(raw)
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{text} is not valid TOML: {e}") from None
    return parse_campaign(data, text)


def replicate_seed(campaign_seed: int, condition: str, replicate: int) -> int:
    """A run's seed, from the campaign's seed, the condition's name and the replicate only."""
    key = f"{campaign_seed}/{condition}/{replicate}".encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:4], "little") & 0x7FFFFFFF


# jobs: what a worker runs, picklable, writing into the campaign directory ---------------


@dataclass(frozen=True)
class LearnJob:
    directory: str
    robot: str
    algorithm: str
    profile: str
    maximiser: str | None
    trials: int
    seed: int
    remeasure: int
    prior: str | None = None
    #: a run directory whose trials are the prior (it must be finished first)
    prior_from: str | None = None

    @property
    def n_trials(self) -> int:
        return self.trials


@dataclass(frozen=True)
class AmplitudeJob:
    path: str
    robot: str
    seed: int
    first: int
    count: int

    @property
    def n_trials(self) -> int:
        return self.count


def run_job(job: LearnJob | AmplitudeJob) -> dict[str, Any]:
    """Run one job to the end (continuing its journal) and return its summary."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    if isinstance(job, AmplitudeJob):
        return _run_amplitude(job)
    return _run_learning(job)


def _run_learning(job: LearnJob) -> dict[str, Any]:
    import numpy as np

    from ..journal import RUN_FILE
    from ..run import LearningRun, RunSettings, best_so_far

    t_start = time.perf_counter()
    d = Path(job.directory)
    summary_path = d / SUMMARY_FILE
    if summary_path.exists():
        return json.loads(summary_path.read_text())
    if (d / RUN_FILE).exists():
        run = LearningRun.resume(d)
    else:
        settings = RunSettings(
            robot=job.robot,
            algorithm=job.algorithm,
            profile=job.profile,
            maximiser=job.maximiser,
            trials=job.trials,
            seed=job.seed,
            prior=job.prior,
            prior_from=job.prior_from,
        )
        run = LearningRun.start(d, settings)
    t_setup = time.perf_counter() - t_start
    t0 = time.process_time()
    try:
        run.run()
        best = run.best()
        t_rec = time.perf_counter()
        rec = run.recommendation()
        t_rec = time.perf_counter() - t_rec
        t_remeasure = time.perf_counter()
        remeasured = run.remeasure(rec.x, job.remeasure) if rec is not None else []
        t_remeasure = time.perf_counter() - t_remeasure
        records = run.journal.records
        summary = {
            "trials": run.n_trials_done,
            "best_trial_cm_s": best[1] if best else None,
            "best_trial_x": [float(v) for v in best[0]] if best else None,
            "curve_cm_s": best_so_far(records),
            "recommended_x": [float(v) for v in rec.x] if rec else None,
            "estimate_cm_s": rec.estimate if rec else None,
            "remeasured_cm_s": remeasured,
            "remeasured_mean_cm_s": float(np.mean(remeasured)) if remeasured else None,
            "stopped_on_yaw": sum(bool(r.stopped_on_yaw) for r in records if r.value is not None),
            "cpu_s": time.process_time() - t0,
            # where this job's time went, in this worker (not part of the results)
            "time_s": {
                "setup": t_setup,
                **run.timings,
                "estimate": t_rec,
                "remeasure": t_remeasure,
            },
        }
        run.journal.write_json(SUMMARY_FILE, summary)
    finally:
        run.close()
    return summary


def _run_amplitude(job: AmplitudeJob) -> dict[str, Any]:
    import numpy as np

    from ..sim.robot import SimRobot

    path = Path(job.path)
    if path.exists():
        return json.loads(path.read_text())
    from ..robots import sim_variant
    from ..sim.models import DEFAULT_MODEL, default_params

    variant, model = sim_variant(parse_robot_spec(job.robot)[1])
    robot = SimRobot(variant, default_params(model or DEFAULT_MODEL), seed=job.seed)
    rng = np.random.default_rng(np.random.SeedSequence(job.seed, spawn_key=(job.first,)))
    gaits = rng.uniform(size=(job.count, 3))
    out = []
    for k, x in enumerate(gaits):
        r = robot.trial(x, job.first + k)
        out.append(
            {
                "x": [float(v) for v in x],
                "amplitude_cm": r.marker_z_amplitude_cm,
                "speed_cm_s": r.result.speed_cm_s,
            }
        )
    result = {"robot": job.robot, "gaits": out}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result))
    os.replace(tmp, path)
    return result


# the campaign directory ------------------------------------------------------------------


class CampaignRun:
    """A campaign bound to its directory: its jobs, what is done, and running the rest."""

    def __init__(self, campaign: Campaign, directory: Path) -> None:
        self.campaign = campaign
        self.directory = Path(directory)
        self._lock = None

    def lock(self) -> None:
        """Hold the campaign for this process: a second `experiment` on it is refused at once,
        naming the process that runs it (each replicate's run is locked on its own too)."""
        from ..journal import DirectoryLock, JournalBusy

        if self._lock is not None:
            return
        lock = DirectoryLock(self.directory)
        try:
            lock.acquire()
        except JournalBusy as e:
            raise CampaignError(
                f"{self.directory} is being run by another tensegrity experiment "
                f"({e.holder}); wait for it to finish, or stop it (Ctrl-C, kill) and continue "
                f"with --resume {self.directory}"
            ) from None
        self._lock = lock

    def unlock(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def holder(self) -> str | None:
        """Who runs the campaign now ("pid N on HOST, since ..."), or None."""
        from ..journal import DirectoryLock

        return DirectoryLock.holder(self.directory)

    def finished(self) -> tuple[int, int]:
        """(replicates finished, replicates in all)."""
        learn = [j for j in self.jobs() if isinstance(j, LearnJob)]
        return sum(self.done(j) for j in learn), len(learn)

    @classmethod
    def create(cls, campaign: Campaign, directory: str | Path) -> CampaignRun:
        d = Path(directory)
        for parent in [d, *d.parents]:
            if parent.exists() and not parent.is_dir():
                what = "is a file" if parent == d else f"is below {parent}, which is a file"
                raise CampaignError(f"cannot create the campaign directory {d}: it {what}")
            if parent.exists():
                break
        if (d / CAMPAIGN_FILE).exists():
            raise CampaignError(f"{d} already holds a campaign; continue it with --resume {d}")
        if d.exists() and any(d.iterdir()):
            raise CampaignError(f"{d} exists and is not empty; give --out a new directory")
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise CampaignError(f"cannot create {d}: {e.strerror or e}") from None
        info = {"format": FORMAT, "campaign": campaign.to_dict()}
        (d / CAMPAIGN_FILE).write_text(json.dumps(info, indent=1) + "\n")
        return cls(campaign, d)

    @classmethod
    def open(cls, directory: str | Path) -> CampaignRun:
        d = Path(directory)
        try:
            info = json.loads((d / CAMPAIGN_FILE).read_text())
        except OSError:
            raise CampaignError(
                f"{d} is not a campaign directory: {CAMPAIGN_FILE} is missing"
            ) from None
        except ValueError as e:
            raise CampaignError(f"{d / CAMPAIGN_FILE} cannot be read: {e}") from None
        if not isinstance(info, dict) or info.get("format") != FORMAT:
            raise CampaignError(f"{d / CAMPAIGN_FILE}: not a {FORMAT} file")
        return cls(Campaign.from_dict(info["campaign"]), d)

    def run_dir(self, condition: Condition, replicate: int) -> Path:
        return self.directory / "runs" / condition.slug / f"rep{replicate:03d}"

    def _condition(self, name: str) -> Condition:
        return next(c for c in self.campaign.conditions if c.name == name)

    def jobs(self) -> list[LearnJob | AmplitudeJob]:
        c = self.campaign
        out: list[LearnJob | AmplitudeJob] = []
        for cond in c.conditions:
            for rep in range(c.replicates):
                out.append(
                    LearnJob(
                        str(self.run_dir(cond, rep)),
                        cond.robot,
                        cond.algorithm,
                        cond.profile,
                        cond.maximiser,
                        c.trials,
                        replicate_seed(c.seed, cond.name, rep),
                        c.remeasure,
                        cond.prior,
                        None
                        if cond.prior_from is None
                        else str(self.run_dir(self._condition(cond.prior_from), rep)),
                    )
                )
        for robot in c.amplitude_robots:
            folder = self.directory / "amplitude" / robot.replace(":", "_")
            seed = replicate_seed(c.seed, f"amplitude/{robot}", 0)
            for first in range(0, c.amplitude_gaits, AMPLITUDE_CHUNK):
                n = min(AMPLITUDE_CHUNK, c.amplitude_gaits - first)
                out.append(
                    AmplitudeJob(str(folder / f"chunk{first:04d}.json"), robot, seed, first, n)
                )
        return out

    @staticmethod
    def done(job: LearnJob | AmplitudeJob) -> bool:
        if isinstance(job, AmplitudeJob):
            return Path(job.path).exists()
        return (Path(job.directory) / SUMMARY_FILE).exists()

    @staticmethod
    def progress_of(job: LearnJob | AmplitudeJob) -> int:
        """Trials of a job done so far (from its journal, which any worker may be writing)."""
        if CampaignRun.done(job):
            return job.n_trials
        if isinstance(job, AmplitudeJob):
            return 0
        try:
            data = (Path(job.directory) / "trials.jsonl").read_bytes()
        except OSError:
            return 0
        return min(data.count(b'"status":"kept"') + data.count(b'"status":"zeroed"'), job.n_trials)

    def run(
        self,
        executor: Executor,
        on_progress: Callable[[int, int], None] | None = None,
        poll_s: float = 0.5,
    ) -> list[dict[str, Any]]:
        """Every job not done yet, through `executor`; on_progress(done, total) as trials end.

        A job that fails is reported after the others have run (its journal keeps what it
        did; the campaign continues with --resume). The campaign is locked meanwhile."""
        held = self._lock is not None
        self.lock()
        try:
            return self._run(executor, on_progress, poll_s)
        finally:
            if not held:
                self.unlock()

    def _run(
        self,
        executor: Executor,
        on_progress: Callable[[int, int], None] | None,
        poll_s: float,
    ) -> list[dict[str, Any]]:
        jobs = self.jobs()
        for job in jobs:
            if isinstance(job, AmplitudeJob):
                Path(job.path).parent.mkdir(parents=True, exist_ok=True)
            else:
                Path(job.directory).parent.mkdir(parents=True, exist_ok=True)
        total = sum(j.n_trials for j in jobs)
        pending: dict[Future, LearnJob | AmplitudeJob] = {}
        # a job whose prior is another job's run waits for that run to finish
        waiting = [j for j in jobs if not self.done(j) and getattr(j, "prior_from", None)]
        for job in jobs:
            if not self.done(job) and job not in waiting:
                pending[executor.submit(run_job, job)] = job
        failures: list[str] = []
        while pending or waiting:
            for job in list(waiting):
                if (Path(job.prior_from) / SUMMARY_FILE).exists():
                    waiting.remove(job)
                    pending[executor.submit(run_job, job)] = job
                elif not any(
                    getattr(j, "directory", None) == job.prior_from for j in pending.values()
                ):
                    waiting.remove(job)  # its source failed: reported with it
                    failures.append(f"{job.directory}: its prior run {job.prior_from} failed")
            finished = [f for f in pending if f.done()]
            for f in finished:
                job = pending.pop(f)
                error = f.exception()
                if error is not None:
                    where = getattr(job, "directory", getattr(job, "path", "?"))
                    failures.append(f"{where}: {type(error).__name__}: {error}")
            if on_progress is not None:
                on_progress(sum(self.progress_of(j) for j in jobs), total)
            if pending:
                time.sleep(poll_s)
        if on_progress is not None:
            on_progress(sum(self.progress_of(j) for j in jobs), total)
        if failures:
            raise CampaignError(
                f"{len(failures)} job(s) failed (the rest finished; fix the cause and continue "
                f"with --resume {self.directory}): " + "; ".join(failures[:3])
            )
        return [run_job(j) for j in jobs]  # all done: each returns its stored summary


def default_executor(workers: int | None = None) -> Executor:
    """A process pool over all cores (or `workers`), its processes started afresh (spawn)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    n = workers or os.cpu_count() or 1
    return ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))


def dask_executor(address: str) -> Executor:
    """The Executor of a dask.distributed cluster at `address` (tcp://host:8786). The workers
    must see the campaign directory at the same path (a shared filesystem)."""
    try:
        from distributed import Client
    except ImportError:
        raise CampaignError(
            "--scheduler needs dask.distributed: pip install 'tensegrity[cluster]'"
        ) from None
    try:
        client = Client(address, timeout=10)
    except OSError as e:
        raise CampaignError(f"no dask scheduler answers at {address}: {e}") from None
    return client.get_executor()


def iter_summaries(run: CampaignRun) -> Iterable[tuple[Condition, int, dict[str, Any]]]:
    for cond in run.campaign.conditions:
        for rep in range(run.campaign.replicates):
            path = run.run_dir(cond, rep) / SUMMARY_FILE
            if path.exists():
                yield cond, rep, json.loads(path.read_text())
