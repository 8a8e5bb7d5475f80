"""The simulator's real-time factor from simulated time, and its accuracy at a smaller step.

    python benchmarks/sim_speed.py [--model v3] [--timestep S] [--gaits 6] [--peer v2]

For each variant: the CPU time of a trial (one core), the real-time factor (simulated
seconds, the 0.3-s settle plus the gait up to its end or its yaw stop, over CPU seconds), the
share of trials stopped on yaw, and the speed error on a fixed set of gaits against the same
gaits at timestep / 4 (no trial noise, same start). Dividing 3.3 s by the wall time instead
would overstate the factor whenever trials stop early on yaw.

Then where a step's time goes in the intact robot at full drive, from MuJoCo's own timers
(mjData.timer), and the same figures for a peer model (default v2) in the same run, so that the
speed-up reads as a ratio on whatever machine runs it.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tensegrity.sim.model import VARIANTS  # noqa: E402
from tensegrity.sim.models import DEFAULT_MODEL, MODELS, default_params  # noqa: E402
from tensegrity.sim.robot import RESETTLE_S, SimRobot  # noqa: E402

GAITS = np.array(
    [
        [0.05, 1.0, 0.05],
        [0.0, 0.0, 1.0],
        [0.1, 0.9, 0.1],
        [1.0, 0.0, 1.0],
        [0.8, 0.3, 0.6],
        [0.0, 1.0, 0.0],
        [0.3, 0.2, 0.9],
        [1.0, 1.0, 1.0],
    ]
)


def speeds(params, variant: str, gaits: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Speeds, CPU s per trial, simulated s per trial, share stopped on yaw."""
    robot = SimRobot(variant, params, seed=0, noise=False)
    out, sim_s, stops = [], 0.0, 0
    t = time.process_time()
    for i, g in enumerate(gaits):
        r = robot.trial(g, i).result
        out.append(r.speed_cm_s)
        sim_s += RESETTLE_S + r.duration_s
        stops += r.stopped_on_yaw
    cpu = time.process_time() - t
    n = len(gaits)
    return np.array(out), cpu / n, sim_s / n, stops / n


def profile(params, seconds: float = 1.5) -> tuple[float, dict[str, float]]:
    """Microseconds per step of the intact robot at full drive (gait [0, 0, 1]), and MuJoCo's
    timers per step, as the trial steps it (its sensors off)."""
    import mujoco

    robot = SimRobot("intact", params, seed=0, noise=False)
    robot.place_for(0)
    m, d = robot.model, robot.data
    target, _, _ = robot.targets(np.array([0.0, 0.0, 1.0]))
    d.ctrl[:3] = target
    m.opt.disableflags = int(m.opt.disableflags) | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    mujoco.mj_step(m, d, nstep=round(0.5 / params.timestep))
    for t in d.timer:
        t.duration, t.number = 0.0, 0
    n = round(seconds / params.timestep)
    t0 = time.process_time()
    mujoco.mj_step(m, d, nstep=n)
    per_step = (time.process_time() - t0) / n * 1e6
    timers = {
        mujoco.mjtTimer(i).name.removeprefix("mjTIMER_").lower(): d.timer[i].duration / n * 1e6
        for i in range(len(d.timer))
        if d.timer[i].number
    }
    return per_step, timers


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", choices=MODELS, default=DEFAULT_MODEL)
    ap.add_argument("--peer", choices=MODELS, default="v2", help="the model to compare with")
    ap.add_argument("--timestep", type=float, default=None, help="default: the model's")
    ap.add_argument("--gaits", type=int, default=6)
    args = ap.parse_args()
    params = default_params(args.model)
    if args.timestep is not None:
        params = params.with_(timestep=args.timestep)
    peer = default_params(args.peer)
    rows = []
    for name, p in ((args.model, params), (args.peer, peer)):
        us, timers = profile(p)
        rows.append((name, p, us, timers))
    keys = [k for k in rows[0][3] if k not in ("step", "forward")]
    print("where a step's time goes, intact robot at full drive (us per step, MuJoCo's timers)")
    print(
        f"{'model':6s} {'step ms':>7s} {'us/step':>8s} {'x real':>7s} "
        + " ".join(f"{k[:10]:>10s}" for k in keys)
    )
    for name, p, us, timers in rows:
        print(
            f"{name:6s} {p.timestep * 1e3:7.3g} {us:8.1f} {p.timestep * 1e6 / us:7.1f} "
            + " ".join(f"{timers.get(k, 0.0):10.2f}" for k in keys)
        )
    print(
        f"{args.model} / {args.peer}: {rows[0][2] / rows[1][2]:.2f} x the time per step, "
        f"{(rows[1][2] / rows[1][1].timestep) / (rows[0][2] / rows[0][1].timestep):.2f} x the "
        "real-time factor\n"
    )
    fine = params.with_(timestep=params.timestep / 4)
    gaits = GAITS[: args.gaits]
    print(
        f"model {args.model}, timestep {params.timestep * 1e3:.3g} ms against "
        f"{fine.timestep * 1e3:.3g} ms, {len(gaits)} gaits, one core"
    )
    print(
        f"{'variant':8s} {'CPU s/trial':>11s} {'sim s/trial':>11s} {'x real time':>12s} "
        f"{'yaw stops':>9s} {'mean |error| cm/s':>18s} {'mean speed':>11s}"
    )
    for variant in VARIANTS:
        v, cpu, sim_s, stops = speeds(params, variant, gaits)
        ref, *_ = speeds(fine, variant, gaits)
        print(
            f"{variant:8s} {cpu:11.3f} {sim_s:11.2f} {sim_s / cpu:12.1f} {stops:9.0%} "
            f"{np.abs(v - ref).mean():18.2f} {ref.mean():11.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
