"""A prior that can be wrong: the learning engine's profiles on landscapes the corner prior
fits (robot-like corners) and on standard test functions it does not, against scikit-optimize
in the same run.

    python benchmarks/prior_robustness.py [--seeds 20] [--trials 30] [--functions ...]
                                          [--sim] [--workers 2]

The real world's classes (REAL_WORLD below: a damaged robot, a prior with one right corner,
noise that grows with speed, a narrow peak, a glitch, other units) are judged against every
other method.

For each function: the median best value found after `trials` evaluations over `seeds` seeds
(higher is better; every function is maximised over [0, 1]^3), per method, and whether the
modern profile with the prior is at least as good as the paper's BO with prior (corner
landscapes) or as BO without prior and as skopt (the others, and `poor-corners`: a family,
one landscape per seed, whose corners are all poor, with noise, where a wrong prior must cost
nothing): not worse by a two-tailed Mann-Whitney test at p < 0.05 over the seeds. --sim adds
the simulated robot (the default model, its intact variant: each evaluation is a 3-s trial).
Also the median suggestion time of `modern` with the prior at 30 observations.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

METHODS = (
    "paper bo-prior",
    "paper bo",
    "random",
    "modern bo-prior",
    "modern bo",
    "skopt gp_minimize",
)
CORNER_LANDSCAPES = ("corners", "sim:intact")
STANDARD = ("branin", "hartmann3", "ackley3", "rosenbrock3", "levy3", "far")
#: a family where the corner prior is wrong (learn/functions.py poor_corners: optimum 10
#: inside, corners at most 2), one landscape per seed, noise sd 1 (10% of the range); scored by
#: the true value of the gait each method observed best, not by its lucky sample
WRONG_PRIOR = ("poor-corners",)
#: what a real robot brings (learn/functions.py FAMILIES; one landscape per seed, noise sd 0.5
#: unless said): a damaged robot (the intact best corner poor, the best gait on an edge 0.35
#: from a corner worth 7), a prior with one right corner, the same with noise that grows with
#: speed (sd 0.1 + 0.1 f), a plateau with a narrow peak (sd 0.2), one glitch (a reading of 1e6
#: at the 5th evaluation of `corners`), and `corners` in two other units (1e-3 and 1e3 times;
#: scored back in its own). Each method is scored on the true value of the gait it
#: recommends (this engine: learn.recommend, the model's best tried gait; skopt: its result)
REAL_WORLD = (
    "damaged-corners",
    "one-right-corner",
    "one-right-corner-hetero",
    "narrow-peak",
    "glitch",
    "corners-milli",
    "corners-kilo",
)
UNITS = {"corners-milli": 1e-3, "corners-kilo": 1e3}


def evaluate(function: str, seed: int):
    """f(x) for one seed of one landscape (the simulated robot: a trial, its noise drawn from
    the seed and the attempt); for a noisy family, (noisy f, true f)."""
    if function == "poor-corners":
        from tensegrity.learn.functions import poor_corners

        true = poor_corners(seed)
        noise = np.random.default_rng(seed)
        return (lambda x: true(x) + float(noise.normal(0.0, 1.0))), true
    if function in REAL_WORLD:
        from tensegrity.learn.functions import FAMILIES, corners

        noise = np.random.default_rng(seed)
        if function in UNITS or function == "glitch":
            unit = UNITS.get(function, 1.0)

            def true(x):
                return float(corners(np.asarray(x)[None])[0])

            count = [0]

            def f(x):
                count[0] += 1
                if function == "glitch" and count[0] == 5:
                    return 1e6
                return unit * (true(x) + float(noise.normal(0.0, 0.5)))

            return f, true
        true = FAMILIES[function.removesuffix("-hetero")](seed)
        if function.endswith("-hetero"):
            return (
                lambda x: (
                    true(x) * (1 + float(noise.normal(0.0, 0.1))) + float(noise.normal(0.0, 0.1))
                )
            ), true
        sd = 0.2 if function == "narrow-peak" else 0.5
        return (lambda x: true(x) + float(noise.normal(0.0, sd))), true
    if function.startswith("sim:"):
        from tensegrity.sim.robot import SimRobot

        robot = SimRobot(function.split(":", 1)[1], seed=seed)
        count = [0]

        def f(x):
            count[0] += 1
            return robot.trial(np.asarray(x), count[0]).result.speed_cm_s

        return f
    from tensegrity.learn.functions import get_function

    fn = get_function(function).fn
    return lambda x: float(fn(np.asarray(x)[None])[0])


def run(args: tuple[str, str, int, int]) -> tuple[str, str, int, float, list[float]]:
    function, method, seed, trials = args
    f = evaluate(function, seed)
    true = None
    if isinstance(f, tuple):
        f, true = f
    if method == "skopt gp_minimize":
        import warnings

        from skopt import gp_minimize

        # skopt says so each time it replaces a repeated point by a random one
        warnings.filterwarnings("ignore", "The objective has been evaluated", UserWarning)

        res = gp_minimize(lambda x: -f(x), [(0.0, 1.0)] * 3, n_calls=trials, random_state=seed)
        best = float(-res.fun) if true is None else true(np.asarray(res.x))
        return function, method, seed, best, []
    from tensegrity.learn import get_profile, make_optimizer
    from tensegrity.learn.optimizer import recommend

    if method == "random":
        profile, algorithm = get_profile("paper"), "random"
    else:
        name, algorithm = method.split()
        profile = get_profile(name)
    opt = make_optimizer(algorithm, profile, seed)
    times = []
    while opt.n_observations < trials:  # a value held back is re-measured: not a trial
        t = time.perf_counter()
        x = opt.ask()
        times.append(time.perf_counter() - t)
        opt.tell(x, f(x))
    # the suggestion a user waits for once `trials` observations are in
    t = time.perf_counter()
    opt.ask()
    times.append(time.perf_counter() - t)
    if function in REAL_WORLD:
        rec = recommend(opt, profile)
        return function, method, seed, true(rec.x), times
    if true is not None:
        return function, method, seed, true(opt.X[int(np.argmax(opt.y))]), times
    return function, method, seed, float(opt.y.max()), times


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument(
        "--functions", nargs="*", default=["corners", *WRONG_PRIOR, *STANDARD, *REAL_WORLD]
    )
    ap.add_argument("--sim", action="store_true", help="add the simulated robot (slow)")
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--out", type=Path, help="write every seed's best value here (JSON)")
    args = ap.parse_args()
    functions = list(args.functions) + (["sim:intact"] if args.sim else [])
    jobs = [(f, m, s, args.trials) for f in functions for m in METHODS for s in range(args.seeds)]
    results: dict[tuple[str, str], list[float]] = {}
    suggest: list[float] = []
    with ProcessPoolExecutor(args.workers) as pool:
        for function, method, _, best, times in pool.map(run, jobs):
            results.setdefault((function, method), []).append(best)
            if method == "modern bo-prior" and len(times) == args.trials + 1:
                suggest.append(times[-1])
    from scipy.stats import mannwhitneyu

    print(f"median best after {args.trials} evaluations over {args.seeds} seeds (maximised)")
    print(f"{'function':12s}" + "".join(f"{m:>19s}" for m in METHODS) + "   modern bo-prior")
    ok_all = True
    ours = "modern bo-prior"
    for function in functions:
        med = {m: float(np.median(results[(function, m)])) for m in METHODS}
        if function in CORNER_LANDSCAPES:
            refs = ["paper bo-prior"]
        elif function in WRONG_PRIOR:
            refs = ["modern bo", "skopt gp_minimize"]
        elif function in REAL_WORLD:
            refs = [m for m in METHODS if m != ours]
        else:
            refs = ["paper bo", "modern bo", "skopt gp_minimize"]
        # "at least as good": not worse by a two-tailed Mann-Whitney test at p < 0.05 (a
        # median a hair lower over 20 seeds is noise, not a loss)
        worse = []
        for r in refs:
            p = mannwhitneyu(results[(function, ours)], results[(function, r)]).pvalue
            if med[r] > med[ours] and p < 0.05:
                worse.append(f"{r} p={p:.2g}")
        ok = not worse
        ok_all &= ok
        verdict = ("PASS" if ok else "MISS") + " (not worse than " + ", ".join(refs) + ")"
        if worse:
            verdict += ": worse than " + "; ".join(worse)
        print(f"{function:12s}" + "".join(f"{med[m]:19.4g}" for m in METHODS) + f"   {verdict}")
    if args.out:
        import json

        data = {f"{f} | {m}": v for (f, m), v in results.items()}
        args.out.write_text(json.dumps(data, indent=1) + "\n")
    if suggest:
        print(
            f"modern bo-prior: median suggestion time at {args.trials} observations "
            f"{np.median(suggest) * 1e3:.1f} ms (target < 10 ms)"
        )
    return 0 if ok_all else 1


if __name__ == "__main__":
    raise SystemExit(main())
