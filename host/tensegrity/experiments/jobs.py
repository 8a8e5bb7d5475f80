"""What a campaign's worker runs: one replicate's learning run, or a chunk of strut-end
amplitudes; picklable, each writing into the campaign directory and returning its summary.
A job that is done returns its stored summary: a finished job is never run twice."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..robots import parse_robot_spec
from .campaign import SUMMARY_FILE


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
