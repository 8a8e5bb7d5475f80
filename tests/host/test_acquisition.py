"""UCB and its maximisers, checked against a dense reference maximisation."""

import dataclasses

import numpy as np
import pytest
from scipy.optimize import minimize
from tensegrity.learn import get_profile, make_optimizer
from tensegrity.learn.acquisition import UCB, Cmaes, SobolLbfgsb, make_maximiser
from tensegrity.learn.functions import FUNCTIONS
from tensegrity.learn.gp import GaussianProcess, SquaredExponential
from tensegrity.learn.means import ConstantMean


def dense_max(objective, per_axis=40):
    axis = np.linspace(0, 1, per_axis)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    values = objective.value(grid)
    best = float(values.max())
    for start in grid[np.argsort(-values)[:30]]:
        res = minimize(
            lambda z: tuple(-a[0] for a in objective.value_and_grad(z[None])),
            start,
            jac=True,
            method="L-BFGS-B",
            bounds=[(0, 1)] * 3,
            options={"ftol": 1e-15, "gtol": 1e-12},
        )
        best = max(best, float(objective.value(np.clip(res.x, 0, 1)[None])[0]))
    return best


def state(profile, algorithm, function, seed, n):
    p = get_profile(profile)
    if function == "hartmann3":
        p = dataclasses.replace(p, y_scale=1.0)
    opt = make_optimizer(algorithm, p, seed, maximiser="sobol-lbfgsb")
    f = FUNCTIONS[function].fn
    for _ in range(n):
        x = opt.ask()
        opt.tell(x, float(f(x)[0]))
    return opt


def test_ucb_value_and_gradient():
    rng = np.random.default_rng(0)
    gp = GaussianProcess(SquaredExponential(0.15), ConstantMean(0.05), 0.01)
    gp.fit(rng.uniform(size=(10, 3)), rng.uniform(size=10))
    X = rng.uniform(size=(8, 3))
    for include_noise in (False, True):
        ucb = UCB(gp, 0.2, include_noise)
        mu, var = gp.predict(X)
        expected = mu + 0.2 * np.sqrt(var + (0.01 if include_noise else 0.0))
        np.testing.assert_allclose(ucb.value(X), expected, rtol=1e-12)
        v, g = ucb.value_and_grad(X)
        np.testing.assert_allclose(v, expected, rtol=1e-12)
        h = 1e-6
        for d in range(3):
            e = np.zeros(3)
            e[d] = h
            fd = (ucb.value(X + e) - ucb.value(X - e)) / (2 * h)
            np.testing.assert_allclose(g[:, d], fd, rtol=1e-4, atol=1e-6)


def test_ucb_refuses_negative_kappa():
    gp = GaussianProcess(SquaredExponential(0.15), ConstantMean(0.0), 0.0)
    with pytest.raises(ValueError, match="kappa must be >= 0, got -1"):
        UCB(gp, -1, False)


@pytest.mark.parametrize(
    "profile,algorithm,function,seed,n",
    [
        ("paper", "bo-prior", "corners", 0, 25),
        ("paper", "bo", "hartmann3", 1, 20),
        ("authors-2018", "bo-prior", "corners", 4, 25),
        ("authors-2018", "bo", "corners", 2, 27),
        ("modern", "bo-prior", "corners", 4, 25),
        ("modern", "bo", "hartmann3", 0, 28),
    ],
)
def test_default_maximiser_reaches_the_dense_optimum(profile, algorithm, function, seed, n):
    opt = state(profile, algorithm, function, seed, n)
    acq = opt.acquisition()
    near = opt.X[np.argsort(-opt.y, kind="stable")[:4]]
    x = SobolLbfgsb().maximise(acq, 3, np.random.default_rng(seed), near=near)
    assert np.all((x >= 0) & (x <= 1))
    assert float(acq.value(x[None])[0]) >= dense_max(acq) - 1e-3


def test_cmaes_maximiser_gets_close_to_the_dense_optimum():
    opt = state("authors-2018", "bo-prior", "corners", 0, 15)
    acq = opt.acquisition()
    x = Cmaes().maximise(acq, 3, np.random.default_rng(0))
    assert float(acq.value(x[None])[0]) >= dense_max(acq) - 1e-2


def test_maximisers_are_deterministic_for_a_generator_seed():
    opt = state("paper", "bo-prior", "corners", 0, 12)
    acq = opt.acquisition()
    for m in (SobolLbfgsb(), Cmaes()):
        a = m.maximise(acq, 3, np.random.default_rng(7))
        b = m.maximise(acq, 3, np.random.default_rng(7))
        assert np.array_equal(a, b)


def test_unknown_maximiser_names_the_allowed_ones():
    with pytest.raises(ValueError, match="cmaes, sobol-lbfgsb"):
        make_maximiser("grid")
    with pytest.raises(ValueError, match="n_starts"):
        SobolLbfgsb(n_screen=4, n_starts=8)
