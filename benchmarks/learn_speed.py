"""Suggestion time and quality of the learning engine against scikit-optimize and bayes_opt.

Hartmann-3 (maximised: its optimum is 3.86278), 30 evaluations, 10 random initial points, the
same seeds for every library. Time per suggestion is tell() plus ask() (scikit-optimize does its
work inside tell), at 20 to 30 observations. Then, on states of this engine's own runs, the
acquisition optimum each maximiser returns against a dense reference (a 100^3 grid plus an
L-BFGS-B polish of its best 20 points).

    python benchmarks/learn_speed.py [--seeds 10] [--states 40]

Needs the bench extras: pip install -e ".[bench]".
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _reference import dense_maximum  # noqa: E402
from tensegrity.learn import get_profile, make_optimizer  # noqa: E402
from tensegrity.learn.acquisition import Cmaes, SobolLbfgsb  # noqa: E402
from tensegrity.learn.functions import hartmann3  # noqa: E402

N_EVALS, N_INIT = 30, 10


def f(x):
    return float(hartmann3(np.asarray(x, float))[0])


def run_engine(profile_name, maximiser, seed):
    p = dataclasses.replace(get_profile(profile_name), y_scale=1.0)
    opt = make_optimizer("bo", p, seed, maximiser=maximiser)
    times, best = [], -np.inf
    x = opt.ask()
    for i in range(N_EVALS):
        y = f(x)
        best = max(best, y)
        t = time.perf_counter()
        opt.tell(x, y)
        if i + 1 < N_EVALS:
            x = opt.ask()
        if 20 <= i + 1 < N_EVALS:
            times.append(time.perf_counter() - t)
    return times, best


def run_skopt(seed):
    from skopt import Optimizer

    opt = Optimizer(
        [(0.0, 1.0)] * 3, base_estimator="GP", n_initial_points=N_INIT, random_state=seed
    )
    times, best = [], -np.inf
    x = opt.ask()
    for i in range(N_EVALS):
        y = f(x)
        best = max(best, y)
        t = time.perf_counter()
        opt.tell(x, -y)
        if i + 1 < N_EVALS:
            x = opt.ask()
        if 20 <= i + 1 < N_EVALS:
            times.append(time.perf_counter() - t)
    return times, best


def run_bayes_opt(seed):
    from bayes_opt import BayesianOptimization

    bo = BayesianOptimization(
        f=None,
        pbounds={f"x{i}": (0.0, 1.0) for i in range(3)},
        random_state=seed,
        verbose=0,
        allow_duplicate_points=True,
    )
    rng = np.random.default_rng(seed)
    times, best = [], -np.inf
    params = {f"x{i}": v for i, v in enumerate(rng.uniform(size=3))}
    for i in range(N_EVALS):
        y = f([params["x0"], params["x1"], params["x2"]])
        best = max(best, y)
        t = time.perf_counter()
        bo.register(params=params, target=y)
        if i + 1 < N_EVALS:
            if i + 1 < N_INIT:
                params = {f"x{k}": v for k, v in enumerate(rng.uniform(size=3))}
            else:
                params = bo.suggest()
        if 20 <= i + 1 < N_EVALS:
            times.append(time.perf_counter() - t)
    return times, best


def speed_table(seeds):
    rows = [
        ("this engine, paper, sobol-lbfgsb (default)", lambda s: run_engine("paper", None, s)),
        ("this engine, paper, cmaes", lambda s: run_engine("paper", "cmaes", s)),
        ("this engine, authors-2018, cmaes", lambda s: run_engine("authors-2018", None, s)),
        ("this engine, modern, sobol-lbfgsb", lambda s: run_engine("modern", None, s)),
        ("scikit-optimize Optimizer (GP)", run_skopt),
        ("bayes_opt suggest", run_bayes_opt),
    ]
    results = {}
    print(f"Hartmann-3, {N_EVALS} evaluations, {N_INIT} random initial, seeds 0..{seeds - 1}")
    print(
        f"{'optimiser':46s} {'median ms':>10s} {'max ms':>9s} {'best median':>12s} {'best min':>9s}"
    )
    for name, fn in rows:
        times, bests = [], []
        for seed in range(seeds):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t, b = fn(seed)
            times += t
            bests.append(b)
        results[name] = np.median(times)
        print(
            f"{name:46s} {np.median(times) * 1e3:10.2f} {np.max(times) * 1e3:9.2f} "
            f"{np.median(bests):12.4f} {np.min(bests):9.4f}",
            flush=True,
        )
    ours = results[rows[0][0]]
    print(
        f"speed-up of the default over scikit-optimize: "
        f"{results['scikit-optimize Optimizer (GP)'] / ours:.0f}x, "
        f"over bayes_opt: {results['bayes_opt suggest'] / ours:.0f}x"
    )


def accuracy_table(n_states):
    from tensegrity.learn.functions import corners

    rng = np.random.default_rng(1234)
    combos = [
        (p, a, fn)
        for p in ("paper", "authors-2018", "modern")
        for a in ("bo-prior", "bo")
        for fn in ("corners", "hartmann3")
    ]
    gaps = {"sobol-lbfgsb": [], "cmaes": []}
    for k in range(n_states):
        profile, algorithm, fname = combos[k % len(combos)]
        p = get_profile(profile)
        if fname == "hartmann3":
            p = dataclasses.replace(p, y_scale=1.0)
        fun = corners if fname == "corners" else hartmann3
        opt = make_optimizer(algorithm, p, seed=k, maximiser="sobol-lbfgsb")
        for _ in range(int(rng.integers(10, 31))):
            x = opt.ask()
            opt.tell(x, float(fun(x)[0]))
        acq = opt.acquisition()
        ref = dense_maximum(acq)
        near = opt.X[np.argsort(-opt.y, kind="stable")[:4]]
        for name, m in (("sobol-lbfgsb", SobolLbfgsb()), ("cmaes", Cmaes())):
            x = m.maximise(acq, 3, np.random.default_rng(k), near=near)
            gaps[name].append(ref - float(acq.value(x[None])[0]))
    print(
        f"\nacquisition optimum against the dense reference, {n_states} states "
        "(3 profiles x 2 algorithms x corners/Hartmann-3, 10-30 observations)"
    )
    print(f"{'maximiser':14s} {'within 1e-3':>12s} {'median gap':>11s} {'max gap':>10s}")
    for name, g in gaps.items():
        g = np.array(g)
        print(
            f"{name:14s} {int((g <= 1e-3).sum()):>5d} of {len(g):<4d} {np.median(g):11.2e} "
            f"{g.max():10.2e}"
        )


def large_table(n_obs: int, n_asks: int) -> None:
    """ask() with n_obs observations: the median over n_asks suggestions in a row, each told
    before the next, so that the refits (each time the data grow by a seventh) are counted
    where they fall; scikit-optimize's tell() + ask() over the same data beside it."""
    print(
        f"\nsuggestion time at {n_obs} observations (Hartmann-3, random data, then"
        f" {n_asks} suggestions told in turn; refits included)"
    )
    print(f"{'optimiser':46s} {'median ms':>10s} {'max ms':>9s}")
    rng = np.random.default_rng(0)
    X0 = rng.uniform(size=(n_obs, 3))
    for name, algorithm in (
        ("this engine, modern, prior", "bo-prior"),
        ("this engine, modern, no prior", "bo"),
    ):
        opt = make_optimizer(algorithm, get_profile("modern"), 0)
        for x in X0:
            opt.tell(x, f(x))
        opt.ask()  # the fit at n_obs: the run has been going
        times = []
        for _ in range(n_asks):
            t = time.perf_counter()
            x = opt.ask()
            times.append(time.perf_counter() - t)
            opt.tell(x, f(x))
        print(f"{name:46s} {np.median(times) * 1e3:10.1f} {max(times) * 1e3:9.1f}")
    from skopt import Optimizer

    sk = Optimizer([(0.0, 1.0)] * 3, base_estimator="GP", n_initial_points=10, random_state=0)
    sk.tell([list(x) for x in X0], [-f(x) for x in X0])
    times = []
    for _ in range(min(n_asks, 5)):
        t = time.perf_counter()
        x = sk.ask()
        sk.tell(x, -f(x))
        times.append(time.perf_counter() - t)
    print(
        f"{'scikit-optimize Optimizer (GP), tell + ask':46s} {np.median(times) * 1e3:10.1f}"
        f" {max(times) * 1e3:9.1f}"
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--states", type=int, default=36)
    ap.add_argument("--large", type=int, default=500, help="observations for the large table")
    args = ap.parse_args()
    speed_table(args.seeds)
    large_table(args.large, 40)
    accuracy_table(args.states)


if __name__ == "__main__":
    main()
