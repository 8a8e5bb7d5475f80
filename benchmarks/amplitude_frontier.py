"""How far a model's strut ends can move within its physical limits: the paper's Fig. 3C alone.

    python benchmarks/amplitude_frontier.py           # model v3, about 30 minutes on one core
    python benchmarks/amplitude_frontier.py --search-seed 1 --journal f1.jsonl
    python benchmarks/amplitude_frontier.py --set motor_offset=0.9   # another build of the model

The calibration (`tensegrity sim calibrate`) weighs the strut-end amplitudes against the paper's
speeds and ratios. This search asks only whether the amplitudes can reach the paper's bands at
all: CMA-ES (pycma) over the model's fitted parameters (calibrate.FREE_BY_MODEL, log space within
the same bounds) minimises how far the soft and the rigid amplitude fall short of twice under the
paper's (soft 1.15 cm of its 2.3, rigid 0.50 of its 0.99), with the calibration's firm penalties
past the physical limits (sag over 5% of the strut length, a damaged robot under 75% of its
height, over 3 N of eccentric force a motor). Each candidate is scored on random gaits (the
paper's measure, read at 240 frames/s) on noise seeds 1000, 1001...; the best within the limits
are then re-scored as `sim_fidelity.py --physics` scores a model: 50 random gaits on an unseen
seed and the worst of all 24 springs removed.

Every candidate is journaled (--journal, one JSON line each); a journal is replayed, not
re-simulated, when the same search is asked again (--resume).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tensegrity.sim.calibrate import (  # noqa: E402
    AMPLITUDE_FACTOR,
    FREE_BY_MODEL,
    TARGETS,
    V3_LIMIT_FIRMNESS,
    figures,
    limit_terms,
    statics,
    within_limits,
)
from tensegrity.sim.models import DEFAULT_MODEL, MODELS, default_params  # noqa: E402
from tensegrity.sim.robot import SimDiverged, SimRobot  # noqa: E402

#: the bands' lower edges (cm): the paper's amplitudes over AMPLITUDE_FACTOR
LOW = {
    "soft_amplitude_cm": TARGETS["soft_amplitude_cm"] / AMPLITUDE_FACTOR,
    "rigid_amplitude_cm": TARGETS["rigid_amplitude_cm"] / AMPLITUDE_FACTOR,
}
#: the springs removed when scoring a candidate (validation removes each of the 24)
SPRINGS_REMOVED = (0, 7, 15)


def amplitude(params, variant: str, seed: int, xs: np.ndarray) -> float:
    """The median strut-end amplitude (cm) of one robot over the gaits `xs`."""
    robot = SimRobot(variant, params, seed=seed)
    return float(np.median([robot.trial(x, i).marker_z_amplitude_cm for i, x in enumerate(xs)]))


def score(args: tuple) -> dict:
    """One candidate's figures and loss: (model, values, seeds, gaits), scored as the search
    scores candidates (on noise seeds 1000...)."""
    model, values, seeds, gaits = args
    params = default_params(model).with_(**values)
    fig: dict[str, float] = {"peak_force_n": params.peak_force_n}
    try:
        fig.update(statics(params, springs_removed=SPRINGS_REMOVED))
        for key, variant in (("soft_amplitude_cm", "intact"), ("rigid_amplitude_cm", "rigid")):
            amps = [
                amplitude(
                    params,
                    variant,
                    1000 + s,
                    np.random.default_rng([1000 + s, 7]).uniform(0.0, 1.0, (gaits, 3)),
                )
                for s in range(seeds)
            ]
            fig[key] = float(np.median(amps))
    except SimDiverged:
        return {"loss": 1e3, "figures": {"diverged": 1.0}, "params": values}
    return {"loss": loss(fig), "figures": fig, "params": values}


def check(args: tuple) -> dict[str, float]:
    """A candidate re-scored as `sim_fidelity.py --physics` scores a model (every spring
    removed; the amplitudes over its random gaits on seed 5000), and the calibration's
    figures of the paper's story on unseen seeds (2000...): what reaching the bands costs.
    (model, values, amplitude gaits, story seeds)."""
    model, values, gaits, seeds = args
    params = default_params(model).with_(**values)
    fig: dict[str, float] = {"peak_force_n": params.peak_force_n}
    try:
        fig.update(statics(params))
        xs = np.random.default_rng(7).uniform(0.0, 1.0, (gaits, 3))
        for key, variant in (("soft_amplitude_cm", "intact"), ("rigid_amplitude_cm", "rigid")):
            fig[key] = amplitude(params, variant, 5000, xs)
    except SimDiverged:
        return {"diverged": 1.0}
    story = figures(params, seeds, seed_base=2000)
    for key in ("intact_best_cm_s", "rigid_ratio", "damaged_ratio", "yaw_stop_fraction"):
        fig[key] = story.get(key, float("nan"))
    return fig


def loss(fig: dict[str, float]) -> float:
    """How far each amplitude falls short of its band (squared log ratio, none inside it), the
    calibration's firm penalties past the physical limits, and a small reward for amplitude
    (so that, the bands reached, the search moves into them rather than stopping at their
    edge)."""
    total = 0.0
    for key, low in LOW.items():
        total += max(0.0, math.log(low / max(fig[key], 1e-6))) ** 2
        total -= 0.01 * math.log(max(fig[key], 1e-6) / low)
    for term in limit_terms(fig, 1.0 + V3_LIMIT_FIRMNESS):  # as firm as in model v3's loss
        total += term
    return total


def in_bands(fig: dict[str, float]) -> bool:
    return not fig.get("diverged") and all(fig[k] >= low for k, low in LOW.items())


def same_candidate(row: dict, values: dict[str, float]) -> bool:
    """Whether a journal line holds these parameter values. Equal to 1e-12, not bit for bit:
    numpy's exp and CMA-ES's linear algebra take other SIMD paths on another CPU and differ
    there in the last bit, and a journal written on one machine must replay on every other."""
    params = row.get("params")
    if not isinstance(params, dict) or params.keys() != values.keys():
        return False
    return all(
        isinstance(params[k], (int, float)) and math.isclose(params[k], v, rel_tol=1e-12)
        for k, v in values.items()
    )


def search(args, mapper) -> list[dict]:
    import cma

    free = FREE_BY_MODEL[args.model]
    names = [f[0] for f in free]
    start = default_params(args.model).with_(**args.set)
    lo = np.log([f[1] for f in free])
    hi = np.log([f[2] for f in free])
    z0 = [
        (math.log(min(max(getattr(start, f[0]), f[1]), f[2])) - a) / (b - a)
        for f, a, b in zip(free, lo, hi, strict=True)
    ]
    es = cma.CMAEvolutionStrategy(
        np.clip(z0, 0.05, 0.95),
        0.3,
        {"bounds": [0, 1], "popsize": args.popsize, "seed": args.search_seed + 1, "verbose": -9},
    )
    done = []
    if args.journal.exists():
        if not args.resume:
            sys.exit(f"{args.journal} exists: continue it with --resume, or name another")
        for number, text in enumerate(args.journal.read_text().splitlines(), 1):
            if not text.strip():
                continue
            try:
                done.append(json.loads(text))
            except ValueError:
                sys.exit(
                    f"{args.journal} line {number} is not a candidate (a run stopped while "
                    "writing it?): remove that line and resume"
                )
    elif not args.journal.parent.is_dir():
        sys.exit(f"--journal {args.journal}: the directory {args.journal.parent} does not exist")
    rows: list[dict] = []
    with open(args.journal, "a", encoding="utf-8") as journal:
        while len(rows) < args.evaluations:
            zs = es.ask()[: args.evaluations - len(rows)]
            values = [
                {
                    **args.set,
                    **dict(zip(names, map(float, np.exp(lo + z * (hi - lo))), strict=True)),
                }
                for z in np.clip(zs, 0, 1)
            ]
            fresh = []
            for k, v in enumerate(values):
                n = len(rows) + k
                if n < len(done):
                    if not same_candidate(done[n], v) or done[n].get("settings") != settings(args):
                        sys.exit(
                            f"{args.journal} line {n + 1} is not the candidate this search asks "
                            "for: it was written with other settings; name another journal"
                        )
                else:
                    fresh.append(k)
            scored = mapper(score, [(args.model, values[k], args.seeds, args.gaits) for k in fresh])
            batch = [dict(done[len(rows) + k]) if k not in fresh else None for k in range(len(zs))]
            for k, row in zip(fresh, scored, strict=True):
                row["settings"] = settings(args)
                batch[k] = row
                journal.write(json.dumps(row) + "\n")
            journal.flush()
            rows += batch
            if len(zs) == args.popsize:
                es.tell(zs, [r["loss"] for r in batch])
    return rows


def settings(args) -> dict:
    return {
        "model": args.model,
        "seeds": args.seeds,
        "gaits": args.gaits,
        "popsize": args.popsize,
        "search_seed": args.search_seed,
    }


def line(name: str, fig: dict[str, float]) -> str:
    if fig.get("diverged"):
        return f"  {name:>8s}  diverged"
    out = (
        f"  {name:>8s} {fig['soft_amplitude_cm']:7.2f} {fig['rigid_amplitude_cm']:6.2f} "
        f"{fig['sag_fraction']:6.3f} {fig['damaged_height_ratio']:6.3f} "
        f"{fig['peak_force_n']:5.2f} {'yes' if in_bands(fig) else 'no':>5s} "
        f"{'yes' if within_limits(fig) else 'no':>6s}"
    )
    if "intact_best_cm_s" in fig:
        out += (
            f" {fig['intact_best_cm_s']:6.1f} {fig['rigid_ratio']:6.2f} "
            f"{fig['damaged_ratio']:6.2f} {fig['yaw_stop_fraction']:5.2f}"
        )
    return out


def report(args, mapper) -> None:
    rows = search(args, mapper)
    ok = [r for r in rows if within_limits(r["figures"])]
    both = [r for r in ok if in_bands(r["figures"])]
    print(f"model {args.model}" + "".join(f", {k} = {v:g}" for k, v in args.set.items()))
    print(
        f"{len(rows)} candidates ({args.seeds} seeds x {args.gaits} random gaits each): "
        f"{sum(in_bands(r['figures']) for r in rows)} reach both bands, {len(ok)} keep "
        f"the limits, {len(both)} both"
    )
    if not ok:
        print("  none keeps the limits: nothing to re-score")
        return
    for key, low in LOW.items():
        best = max(r["figures"][key] for r in ok)
        print(
            f"  within the limits, largest {key[:-3].replace('_', ' ')}: {best:.2f} cm "
            f"(band from {low:.2f})"
        )
    ok.sort(key=lambda r: r["loss"])
    chosen = ok[: args.validate]
    if not chosen:
        return
    print(
        f"the {len(chosen)} best within the limits, re-scored ('unseen') on "
        f"{args.validation_gaits} random gaits (seed 5000) with every spring removed, and "
        f"the paper's story on {args.validation_seeds} unseen seeds (the calibration's gaits):"
    )
    print(
        f"  {'':>8s} {'soft cm':>7s} {'rigid':>6s} {'sag':>6s} {'damgd':>6s} {'N':>5s} "
        f"{'bands':>5s} {'limits':>6s} {'cm/s':>6s} {'rigid':>6s} {'damgd':>6s} {'yaw':>5s}"
    )
    checked = mapper(
        check,
        [(args.model, r["params"], args.validation_gaits, args.validation_seeds) for r in chosen],
    )
    passed = 0
    for r, fig in zip(chosen, checked, strict=True):
        print(line(f"#{rows.index(r) + 1}", r["figures"]))
        print(line("unseen", fig))
        passed += in_bands(fig) and within_limits(fig)
    print(
        f"{passed} of {len(chosen)} reach both bands within the limits on unseen seeds: "
        + ("PASS" if passed else "MISS")
    )


def main(argv=None) -> int:
    import multiprocessing

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=DEFAULT_MODEL, choices=MODELS[1:])
    ap.add_argument("--evaluations", type=int, default=120, help="candidates (default 120)")
    ap.add_argument("--popsize", type=int, default=10, help="CMA-ES population (default 10)")
    ap.add_argument("--seeds", type=int, default=2, help="noise seeds a candidate (default 2)")
    ap.add_argument("--gaits", type=int, default=6, help="random gaits a seed (default 6)")
    ap.add_argument("--search-seed", type=int, default=0, help="CMA-ES's seed (default 0)")
    ap.add_argument(
        "--validate", type=int, default=5, help="re-score this many of the best (default 5)"
    )
    ap.add_argument(
        "--validation-gaits", type=int, default=50, help="random gaits (default 50, as Fig. 3C)"
    )
    ap.add_argument(
        "--validation-seeds", type=int, default=2, help="noise seeds of the story (default 2)"
    )
    ap.add_argument("--journal", type=Path, default=Path("amplitude-frontier.jsonl"))
    ap.add_argument("--resume", action="store_true", help="continue --journal")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a parameter held at another value than the model's (not searched)",
    )
    args = ap.parse_args(argv)
    free = {f[0] for f in FREE_BY_MODEL[args.model]}
    fixed = {}
    for item in args.set:
        name, _, value = item.partition("=")
        if name in free:
            ap.error(f"--set {item}: {name} is searched; hold only parameters that are not")
        try:
            default_params(args.model).with_(**{name: float(value)})
        except (TypeError, ValueError) as e:
            ap.error(f"--set {item}: {e}")
        fixed[name] = float(value)
    args.set = fixed
    counts = ("evaluations", "seeds", "gaits", "jobs", "validation_gaits", "validation_seeds")
    for name in counts:
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.popsize < 2 or args.validate < 0:
        ap.error("--popsize must be >= 2 and --validate >= 0")

    if args.jobs == 1:
        report(args, lambda f, xs: list(map(f, xs)))
        return 0
    # spawned, not forked: a fork of a process with threads (a test runner's, a GUI's) can
    # deadlock in the child on a lock another thread held, and a forked child keeps every
    # pipe its parent had open (a subprocess then never sees its stdin close)
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        report(args, pool.map)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
