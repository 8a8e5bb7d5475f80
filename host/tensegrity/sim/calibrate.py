"""Fit the simulator's unknown physical parameters to the paper's figures with CMA-ES.

Targets (Rieffel & Mouret 2018; see docs/simulation.md): the intact robot's best gaits around
12-18 cm/s (15 taken), the rigid replica at 62% and the damaged robot at 57% of the intact robot's
best, vertical marker amplitude 2.3 cm soft and 0.99 cm rigid, and few trials stopped on yaw.
Outcomes are chaotic, so every candidate is scored over several seeds.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .model import SimParams
from .robot import SimRobot

#: (name, low, high): searched in log space
FREE = (
    ("eccentric_mass_g", 0.4, 2.5),
    ("full_speed_hz", 50.0, 130.0),
    ("contact_timeconst", 0.004, 0.04),
    ("friction", 0.4, 1.4),
    ("rest_fraction", 0.35, 0.95),
    ("torsional_friction", 0.0001, 0.005),
)

TARGETS = {
    "intact_best_cm_s": 15.0,
    "rigid_ratio": 7.1 / 11.5,
    "damaged_ratio": 6.5 / 11.5,
    "soft_amplitude_cm": 2.3,
    "rigid_amplitude_cm": 0.99,
    "yaw_stop_fraction": 0.2,
}

#: gaits near the corners the paper found best, plus two elsewhere
GAITS = np.array(
    [
        [0.05, 1.0, 0.05],
        [0.0, 0.0, 1.0],
        [0.1, 0.9, 0.1],
        [0.0, 1.0, 0.0],
        [1.0, 0.0, 1.0],
        [0.0, 0.1, 0.9],
        [0.9, 0.1, 0.9],
        [0.8, 0.3, 0.6],
    ]
)


@dataclass
class Score:
    loss: float
    figures: dict[str, float]
    params: dict[str, float]


def figures(
    params: SimParams, seeds: int, gaits: np.ndarray = GAITS, seed_base: int = 1000
) -> dict[str, float]:
    """The calibration figures of one parameter set (each gait run once per seed).

    Calibration scores seeds 1000, 1001...; validate on others (seed_base=2000).
    """
    out: dict[str, float] = {}
    best = {}
    yaw_stops = []
    for variant in ("intact", "rigid", "damaged"):
        speeds = np.zeros((seeds, len(gaits)))
        amps = []
        for s in range(seeds):
            robot = SimRobot(variant, params, seed=seed_base + s)
            for g, x in enumerate(gaits):
                r = robot.trial(x, g)
                speeds[s, g] = r.result.speed_cm_s
                amps.append(r.marker_z_amplitude_cm)
                if variant == "intact":
                    yaw_stops.append(r.result.stopped_on_yaw)
        # the best gait on average over seeds: what learning would settle on
        best[variant] = float(speeds.mean(0).max())
        if variant != "damaged":
            out[f"{'soft' if variant == 'intact' else 'rigid'}_amplitude_cm"] = float(
                np.median(amps)
            )
    out["intact_best_cm_s"] = best["intact"]
    out["rigid_ratio"] = best["rigid"] / max(best["intact"], 1e-6)
    out["damaged_ratio"] = best["damaged"] / max(best["intact"], 1e-6)
    out["yaw_stop_fraction"] = float(np.mean(yaw_stops))
    return out


def loss(fig: dict[str, float]) -> float:
    total = 0.0
    for key, target in TARGETS.items():
        if key == "yaw_stop_fraction":
            total += max(0.0, fig[key] - target) ** 2 * 4.0
        else:
            total += math.log(max(fig[key], 1e-6) / target) ** 2
    return total


def calibrate(
    evaluations: int = 48,
    seeds: int = 2,
    popsize: int = 8,
    seed: int = 0,
    start: SimParams | None = None,
    on_score: Callable[[Score], None] | None = None,
) -> Score:
    import cma

    start = start or SimParams()
    lo = np.log([f[1] for f in FREE])
    hi = np.log([f[2] for f in FREE])

    def to_params(z: np.ndarray) -> SimParams:
        values = np.exp(lo + np.clip(z, 0, 1) * (hi - lo))
        return start.with_(**{f[0]: float(v) for f, v in zip(FREE, values, strict=True)})

    z0 = np.array(
        [
            (math.log(getattr(start, f[0])) - a) / (b - a)
            for f, a, b in zip(FREE, lo, hi, strict=True)
        ]
    )
    es = cma.CMAEvolutionStrategy(
        np.clip(z0, 0.05, 0.95),
        0.25,
        {
            "bounds": [0, 1],
            "popsize": popsize,
            "seed": seed + 1,
            "verbose": -9,
            "maxfevals": evaluations,
        },
    )
    best: Score | None = None
    while not es.stop():
        zs = es.ask()
        losses = []
        for z in zs:
            p = to_params(np.asarray(z))
            fig = figures(p, seeds)
            score = Score(loss(fig), fig, {f[0]: getattr(p, f[0]) for f in FREE})
            losses.append(score.loss)
            if best is None or score.loss < best.loss:
                best = score
            if on_score is not None:
                on_score(score)
        es.tell(zs, losses)
    assert best is not None
    return best


def main() -> None:  # pragma: no cover - exercised through the CLI
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--evaluations", type=int, default=48)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--out", default="calibration.jsonl")
    args = ap.parse_args()
    t0 = time.monotonic()
    with open(args.out, "a", encoding="utf-8") as f:

        def log(score: Score) -> None:
            f.write(
                json.dumps(
                    {
                        "loss": score.loss,
                        "figures": score.figures,
                        "params": score.params,
                        "t": time.monotonic() - t0,
                    }
                )
                + "\n"
            )
            f.flush()

        best = calibrate(args.evaluations, args.seeds, on_score=log)
    print(json.dumps({"loss": best.loss, "figures": best.figures, "params": best.params}))


if __name__ == "__main__":
    main()
