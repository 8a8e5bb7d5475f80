"""How close the simulated robot (model v3 by default) is to the physical one and to the paper.

    python benchmarks/sim_fidelity.py --physics            # the physical targets, minutes
    python benchmarks/sim_fidelity.py --rods 2000,20000,100000   # the rigid replica's rods
    python benchmarks/sim_fidelity.py [--campaign DIR]     # and the paper's story (a campaign)
    python benchmarks/sim_fidelity.py --story --campaign DIR   # the story alone

One line per target: its name, the measured value, the target, the paper's value where there is
one, PASS or MISS. The story is read from a finished `tensegrity experiment paper` directory
(--campaign), or run into one (--out, about 30 minutes on 2 cores), and reported both as the
best trial after 30 and as the found gait re-run on fresh noise.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tensegrity.sim.calibrate import FITTED_BY_MODEL, GAITS, heights  # noqa: E402
from tensegrity.sim.models import DEFAULT_MODEL, MODELS, default_params  # noqa: E402
from tensegrity.sim.robot import RESETTLE_S, SimRobot  # noqa: E402

PAPER = {"rigid_ratio": 7.1 / 11.5, "damaged_ratio": 6.5 / 11.5, "prior_random_ratio": 11.5 / 5.4}
#: the paper's best regions: {-100%, +100%, -100%} and {-100%, -100%, +100%} as policy values
PAPER_CORNERS = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
lines: list[tuple[str, str, str, str, bool]] = []


def report(name: str, value: str, target: str, paper: str, ok: bool) -> None:
    lines.append((name, value, target, paper, ok))
    print(
        f"{name:44s} {value:>16s}  target {target:18s} paper {paper:14s} "
        f"{'PASS' if ok else 'MISS'}",
        flush=True,
    )


def motor_speed_hz(params) -> float:
    """The rotor speed the simulated motor reaches at full drive, with the robot on the floor."""
    robot = SimRobot("intact", params, seed=0, noise=False)
    robot.place_for(0)
    robot.data.ctrl[:3] = robot._omega
    import mujoco

    hinges = [
        j for j in range(robot.model.njnt) if robot.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    dofs = [robot.model.jnt_dofadr[j] for j in hinges]
    mujoco.mj_step(robot.model, robot.data, nstep=round(0.6 / params.timestep))
    w = []
    for _ in range(50):
        mujoco.mj_step(robot.model, robot.data, nstep=round(0.004 / params.timestep))
        w.append(np.abs(robot.data.qvel[dofs]).mean())
    robot.stop()
    return float(np.mean(w)) / (2 * math.pi)


def gait_speeds(params, seeds: int, gaits=GAITS) -> tuple[np.ndarray, list[bool], float, float]:
    """Speeds (seeds x gaits), yaw stops, simulated trial seconds and wall seconds."""
    speeds = np.zeros((seeds, len(gaits)))
    stops = []
    sim_s = wall = 0.0
    for s in range(seeds):
        robot = SimRobot("intact", params, seed=3000 + s)
        for g, x in enumerate(gaits):
            t = time.process_time()
            r = robot.trial(x, g)
            wall += time.process_time() - t
            sim_s += RESETTLE_S + r.result.duration_s  # the settle is simulated too
            speeds[s, g] = r.result.speed_cm_s
            stops.append(r.result.stopped_on_yaw)
    return speeds, stops, sim_s, wall


def physics(model: str, seeds: int) -> None:
    params = default_params(model)
    force = params.peak_force_n if hasattr(params, "peak_force_n") else float("nan")
    report(
        "peak eccentric force per motor (N), at no load",
        f"{force:.2f}",
        "<= 3",
        "1-2 (ERM)",
        force <= 3.0,
    )
    hz = motor_speed_hz(params)
    m = getattr(params, "eccentric_moment_g_mm", float("nan")) * 1e-6
    reached = m * (2 * math.pi * hz) ** 2
    report(
        "  force at the speed reached on the robot (N)",
        f"{reached:.2f} ({hz:.0f} Hz)",
        "<= 3",
        "",
        reached <= 3.0,
    )
    free = FITTED_BY_MODEL[model]
    at_bound = [
        f[0]
        for f in free
        if min(
            abs(math.log(getattr(params, f[0]) / f[1])), abs(math.log(getattr(params, f[0]) / f[2]))
        )
        < 0.01
    ]
    report(
        "fitted parameters at a search bound",
        ", ".join(at_bound) or "none",
        "none",
        "",
        not at_bound,
    )
    h = heights(params)
    sag = (h["ideal"] - h["intact"]) / params.strut_length
    report(
        "static sag (fraction of the strut length)", f"{sag:.3f}", "<= 0.05", "~0.05", sag <= 0.05
    )
    worst = min(h["damaged"]) / h["intact"]
    report(
        "damaged height / intact, worst of 24 springs",
        f"{worst:.2f}",
        ">= 0.75",
        "keeps its shape",
        worst >= 0.75,
    )
    speeds, stops, sim_s, wall = gait_speeds(params, seeds)
    half, _, _, _ = gait_speeds(params.with_(timestep=params.timestep / 2), seeds)
    worst = convergence(params.timestep, speeds, half)
    report(
        "step halved: |change| / its standard error",
        f"{worst:.2f}",
        "<= 2 every gait",
        "",
        worst <= 2.0,
    )
    yaw = float(np.mean(stops))
    report("trials stopped on yaw, corner gaits", f"{yaw:.2f}", "<= 0.30", "few", yaw <= 0.30)
    rtf = sim_s / wall
    report("real-time factor, one core (simulated s / CPU s)", f"{rtf:.1f}", ">= 10", "", rtf >= 10)
    print(
        f"  (gait speeds, mean over {seeds} seeds, cm/s: "
        + " ".join(f"{v:.1f}" for v in speeds.mean(0))
        + ")"
    )
    amplitudes(params, seeds)


def convergence(step: float, a: np.ndarray, b: np.ndarray) -> float:
    """Per gait: the mean speed over the seeds at the step and at half of it, their difference
    and its standard error (independent samples: chaotic contact decorrelates the trajectories
    of one seed at two steps). Returns the worst |difference| / standard error."""
    n_a, n_b = len(a), len(b)
    diff = a.mean(0) - b.mean(0)
    se = np.sqrt(a.var(0, ddof=1) / n_a + b.var(0, ddof=1) / n_b)
    ratio = np.abs(diff) / np.maximum(se, 1e-12)
    print(
        f"  {'gait':>18s} {f'{step * 1e3:.3g} ms':>9s} {f'{step * 5e2:.3g} ms':>9s} "
        f"{'change':>7s} {'s.e.':>6s} {'ratio':>6s}   (mean speed over {n_a} seeds, cm/s)"
    )
    for g, x in enumerate(GAITS):
        print(
            f"  {str(np.round(x, 2).tolist()):>18s} {a[:, g].mean():9.2f} {b[:, g].mean():9.2f} "
            f"{diff[g]:+7.2f} {se[g]:6.2f} {ratio[g]:6.2f}"
        )
    return float(ratio.max())


def amplitudes(params, seeds: int, gaits: int = 50) -> None:
    """The paper's Fig. 3C: the vertical amplitude of the 4 top strut ends over random gaits
    (its 50), soft and rigid, and the rigid replica's speed at the calibration gaits."""
    rng = np.random.default_rng(7)
    xs = rng.uniform(0.0, 1.0, (gaits, 3))
    amp = {}
    for variant in ("intact", "rigid"):
        robot = SimRobot(variant, params, seed=5000)
        amp[variant] = float(
            np.median([robot.trial(x, i).marker_z_amplitude_cm for i, x in enumerate(xs)])
        )
    soft, rigid = amp["intact"], amp["rigid"]
    report(
        f"strut-end amplitude soft, {gaits} random gaits (cm)",
        f"{soft:.2f}",
        "1.15-4.6",
        "2.3",
        1.15 <= soft <= 4.6,
    )
    report("  rigid (cm)", f"{rigid:.2f}", "0.50-2.0", "0.99", 0.495 <= rigid <= 1.98)
    ratio = soft / max(rigid, 1e-9)
    report("  ratio soft / rigid", f"{ratio:.1f}", "1.5-3.5", "2.3", 1.5 <= ratio <= 3.5)


def rods(params, stiffnesses: list[float], gaits: int = 20) -> None:
    """The rigid replica's strut-end amplitude and speed against its rods' stiffness (the
    paper's rods are carbon: far stiffer than the step can integrate), at the model's step and
    at a fifth of it: how much of the replica's vibration the chosen stiffness decides."""
    rng = np.random.default_rng(11)
    xs = rng.uniform(0.0, 1.0, (gaits, 3))
    print(f"rigid replica against its rods' stiffness ({gaits} random gaits, medians)")
    print(f"  {'N/m':>8s} {'step ms':>8s} {'amplitude cm':>13s} {'speed cm/s':>11s}")
    for k in stiffnesses:
        for step in (params.timestep, params.timestep / 5):
            p = params.with_(rod_stiffness=k, timestep=step)
            try:
                robot = SimRobot("rigid", p, seed=6000)
                rs = [robot.trial(x, i) for i, x in enumerate(xs)]
            except Exception as e:  # a step too coarse for the rods: MuJoCo diverges
                print(f"  {k:8.0f} {step * 1e3:8.3g}   diverges ({type(e).__name__})")
                continue
            amp = np.median([r.marker_z_amplitude_cm for r in rs])
            speed = np.median([r.result.speed_cm_s for r in rs])
            print(f"  {k:8.0f} {step * 1e3:8.3g} {amp:13.2f} {speed:11.2f}", flush=True)


def story(directory: Path) -> None:
    from tensegrity.experiments.runner import CampaignRun, iter_summaries
    from tensegrity.experiments.stats import mann_whitney

    run = CampaignRun.open(directory)
    best: dict[str, list[float]] = {}
    fresh: dict[str, list[float]] = {}
    xs: dict[str, list[list[float]]] = {}
    yaw: dict[str, list[float]] = {}
    for cond, _, s in iter_summaries(run):
        best.setdefault(cond.name, []).append(s["best_trial_cm_s"])
        fresh.setdefault(cond.name, []).append(s["remeasured_mean_cm_s"])
        xs.setdefault(cond.name, []).append(s["recommended_x"])
        yaw.setdefault(cond.name, []).append(s["stopped_on_yaw"] / s["trials"])
    n = min(len(v) for v in best.values())
    print(f"the story, {n} replicates per condition ({directory})")
    for label, data in (("best trial after 30", best), ("found gait on fresh noise", fresh)):
        med = {k: float(np.median(v)) for k, v in data.items()}
        print("  " + label + ": " + ", ".join(f"{k} {v:.1f}" for k, v in med.items()))
        for a, b in (("bo-prior/intact", "bo/intact"), ("bo/intact", "random/intact")):
            t = mann_whitney(a, data[a], b, data[b])
            ok = med[a] > med[b] and t.p < 0.05
            report(f"{label}: {a} > {b}", f"p={t.p:.3g}", "p < 0.05, higher", "", ok)
        for key, num, den in (
            ("rigid_ratio", "bo-prior/rigid", "bo-prior/intact"),
            ("damaged_ratio", "bo-prior/damaged", "bo-prior/intact"),
            ("prior_random_ratio", "bo-prior/intact", "random/intact"),
        ):
            r = med[num] / med[den]
            ok = abs(r / PAPER[key] - 1) <= 0.25
            report(
                f"{label}: {key}",
                f"{r:.2f}",
                f"{PAPER[key] * 0.75:.2f}-{PAPER[key] * 1.25:.2f}",
                f"{PAPER[key]:.2f}",
                ok,
            )
    gaits = np.array([x for x in xs["bo-prior/intact"] if x is not None])
    near = np.min(np.abs(gaits[:, None, :] - PAPER_CORNERS[None]).max(-1), 1) <= 0.25
    corners = np.round(gaits)
    at_any = np.abs(gaits - corners).max(1) <= 0.25
    report(
        "found gaits near the paper's two corners",
        f"{near.mean():.2f}",
        ">= 0.5",
        "(0,1,0),(0,0,1)",
        near.mean() >= 0.5,
    )
    report("  found gaits near any corner", f"{at_any.mean():.2f}", "", "corners", True)
    yaw_frac = float(np.mean(yaw["bo-prior/intact"]))
    report(
        "trials stopped on yaw while learning (bo-prior)",
        f"{yaw_frac:.2f}",
        "<= 0.30",
        "",
        yaw_frac <= 0.30,
    )
    amp = {}
    for p in sorted((directory / "amplitude").glob("*/chunk*.json")):
        d = json.loads(p.read_text())
        amp.setdefault(d["robot"], []).extend(g["amplitude_cm"] for g in d["gaits"])
    if amp:
        soft = float(np.median(next(v for k, v in amp.items() if "intact" in k)))
        rigid = float(np.median(next(v for k, v in amp.items() if "rigid" in k)))
        report(
            "strut-end amplitude soft vs rigid (cm)",
            f"{soft:.2f} vs {rigid:.2f}",
            "soft > rigid",
            "2.3 vs 0.99",
            soft > rigid,
        )
        report(
            "  amplitude ratio soft / rigid",
            f"{soft / max(rigid, 1e-9):.1f}",
            "~2.3",
            "2.3",
            2.3 * 0.75 <= soft / max(rigid, 1e-9) <= 2.3 * 1.25,
        )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--physics", action="store_true", help="only the physical targets")
    ap.add_argument("--story", action="store_true", help="only the story (of --campaign)")
    ap.add_argument(
        "--rods",
        type=lambda v: [float(x) for x in v.split(",")],
        help="only the rigid replica against these rod stiffnesses (N/m, comma-separated)",
    )
    ap.add_argument("--model", default=DEFAULT_MODEL, choices=MODELS)
    ap.add_argument("--seeds", type=int, default=8, help="noise seeds per gait (default 8)")
    ap.add_argument(
        "--campaign", type=Path, help="a finished paper campaign to read the story from"
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=Path("fidelity-campaign"),
        help="where to run the paper campaign when --campaign is not given",
    )
    args = ap.parse_args()
    print(f"model {args.model}")
    if args.rods:
        rods(default_params(args.model), args.rods)
        return 0
    if not args.story:
        physics(args.model, args.seeds)
    if not args.physics:
        directory = args.campaign
        if directory is None:
            import subprocess
            import sys

            directory = args.out
            cmd = [
                sys.executable,
                "-m",
                "tensegrity",
                "experiment",
                "paper",
                "--out",
                str(directory),
                "--quiet",
            ]
            if (directory / "campaign.json").exists():
                cmd = [
                    sys.executable,
                    "-m",
                    "tensegrity",
                    "experiment",
                    "--resume",
                    str(directory),
                    "--quiet",
                ]
            subprocess.run(cmd, check=True)
        story(directory)
    missed = [x[0] for x in lines if not x[4]]
    print(
        f"{len(lines) - len(missed)} of {len(lines)} targets met"
        + (f"; missed: {', '.join(missed)}" if missed else "")
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
