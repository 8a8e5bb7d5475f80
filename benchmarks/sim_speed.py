"""Wall time per simulated 3-s trial, and its accuracy against a 4x smaller timestep.

    python benchmarks/sim_speed.py [--timestep 0.0002] [--gaits 6]

For each variant: the wall time of a trial (one core), the real-time factor, and the speed error
on a fixed set of gaits against the same gaits at timestep / 4 (no trial noise, same start).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tensegrity.sim.model import VARIANTS, SimParams  # noqa: E402
from tensegrity.sim.robot import SimRobot  # noqa: E402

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


def speeds(variant: str, timestep: float, gaits: np.ndarray) -> tuple[np.ndarray, float]:
    robot = SimRobot(variant, SimParams(timestep=timestep), seed=0, noise=False)
    out = []
    t = time.perf_counter()
    for i, g in enumerate(gaits):
        out.append(robot.trial(g, i).result.speed_cm_s)
    return np.array(out), (time.perf_counter() - t) / len(gaits)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--timestep", type=float, default=SimParams().timestep)
    ap.add_argument("--gaits", type=int, default=6)
    args = ap.parse_args()
    gaits = GAITS[: args.gaits]
    print(
        f"timestep {args.timestep * 1e3:.3g} ms against {args.timestep / 4 * 1e3:.3g} ms, "
        f"{len(gaits)} gaits, one core"
    )
    print(
        f"{'variant':8s} {'s/trial':>8s} {'x real time':>12s} {'mean |error| cm/s':>18s} "
        f"{'mean speed':>11s}"
    )
    for variant in VARIANTS:
        v, wall = speeds(variant, args.timestep, gaits)
        ref, _ = speeds(variant, args.timestep / 4, gaits)
        # a trial also settles 0.3 s before its 3 s
        print(
            f"{variant:8s} {wall:8.3f} {3.3 / wall:12.1f} {np.abs(v - ref).mean():18.2f} "
            f"{ref.mean():11.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
