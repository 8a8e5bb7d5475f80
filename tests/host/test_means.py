"""The prior's values at the corners, the centre and far from its points, for each profile."""

import math

import numpy as np
import pytest
from tensegrity.learn import get_profile
from tensegrity.learn.gp import SquaredExponential
from tensegrity.learn.means import ConstantMean, corner_points, corner_prior
from tensegrity.learn.optimizer import BayesOpt


def prior_of(profile_name):
    return BayesOpt(get_profile(profile_name), prior=True, seed=0)._prior_mean


def test_corner_points_are_the_eight_corners():
    c = corner_points(3)
    assert c.shape == (8, 3)
    assert {tuple(p) for p in c} == {(a, b, d) for a in (0, 1) for b in (0, 1) for d in (0, 1)}


def test_paper_prior_goes_through_its_nine_points():
    prior = prior_of("paper")
    np.testing.assert_allclose(prior(corner_points(3)), 0.3, atol=1e-6)
    assert prior(np.array([[0.5, 0.5, 0.5]]))[0] == pytest.approx(0.0, abs=1e-6)
    # far from all nine points (beta = 0.15) the printed prior GP has mean 0
    far = np.array([[0.25, 0.25, 0.25], [0.75, 0.25, 0.5], [0.5, 0.0, 0.5]])
    np.testing.assert_allclose(prior(far), 0.0, atol=1e-3)


def test_authors_prior_values_as_their_code_computed():
    prior = prior_of("authors-2018")
    # limbo GP with constant 0.05 through y = 0.3 at noise 0.05: 0.05 + 0.25 / 1.05
    corner = 0.05 + 0.25 / 1.05
    np.testing.assert_allclose(prior(corner_points(3)), corner, rtol=1e-4)
    assert corner == pytest.approx(0.288, abs=1e-3)
    assert prior(np.array([[0.5, 0.5, 0.5]]))[0] == pytest.approx(0.00238, abs=2e-4)
    assert prior(np.array([[0.25, 0.75, 0.25]]))[0] == pytest.approx(0.05, abs=5e-3)


def test_prior_is_symmetric_over_corners_and_peaks_there():
    prior = prior_of("paper")
    line = np.linspace(0, 1, 101)[:, None] * np.ones((1, 3))
    values = prior(line)
    assert values[0] == pytest.approx(values[-1])
    assert values.argmax() in (0, 100)


def test_prior_gradient_matches_finite_differences():
    prior = corner_prior(SquaredExponential(0.15 * math.sqrt(2)), 0.3, 0.0, 0.05, 0.05)
    X = np.random.default_rng(0).uniform(size=(5, 3))
    g = prior.grad(X)
    h = 1e-6
    for d in range(3):
        e = np.zeros(3)
        e[d] = h
        np.testing.assert_allclose(g[:, d], (prior(X + e) - prior(X - e)) / (2 * h), atol=1e-7)


def test_constant_mean():
    m = ConstantMean(0.05)
    assert np.all(m(np.zeros((4, 3))) == 0.05)
    assert np.all(m.grad(np.zeros((4, 3))) == 0.0)
