"""A campaign bound to its directory: its jobs, what is done, and running the rest through any
Executor (a process pool here, a dask.distributed cluster), locked against a second runner."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, Future
from pathlib import Path
from typing import Any

from .campaign import (
    AMPLITUDE_CHUNK,
    CAMPAIGN_FILE,
    FORMAT,
    SUMMARY_FILE,
    Campaign,
    CampaignError,
    Condition,
    replicate_seed,
)
from .jobs import AmplitudeJob, LearnJob, run_job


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
        from ..journal.files import file_in_the_way

        d = Path(directory)
        why = file_in_the_way(d)
        if why is not None:
            raise CampaignError(f"cannot create the campaign directory {d}: {why}")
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
        return min(
            data.count(b'"status":"kept"') + data.count(b'"status":"zeroed"'),
            job.n_trials,
        )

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
