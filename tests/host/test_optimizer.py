"""Ask/tell: determinism, the error paths, discarded trials, replay."""

import numpy as np
import pytest
from tensegrity.learn import ALGORITHMS, BayesOpt, RandomSearch, get_profile, make_optimizer
from tensegrity.learn.functions import corners


def run(opt, n, discard_every=0):
    xs = []
    for i in range(n):
        x = opt.ask()
        if discard_every and i % discard_every == 0:
            opt.tell(x, None)
            assert np.array_equal(opt.ask(), x)  # a discarded trial leaves the suggestion
        opt.tell(x, float(corners(x)[0]))
        xs.append(x)
    return np.array(xs)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("profile", ["paper", "authors-2018", "modern"])
def test_same_seed_same_suggestions_bit_for_bit(algorithm, profile):
    # past bo's 10 random starts; bo-prior models from its first suggestion on
    n = 13 if algorithm == "bo" else 8
    a = run(make_optimizer(algorithm, get_profile(profile), seed=5), n)
    b = run(make_optimizer(algorithm, get_profile(profile), seed=5), n, discard_every=4)
    assert a.tobytes() == b.tobytes()
    c = run(make_optimizer(algorithm, get_profile(profile), seed=6), n)
    assert a.tobytes() != c.tobytes()


def test_a_rebuilt_optimizer_suggests_what_the_original_would():
    opt = make_optimizer("bo-prior", get_profile("paper"), seed=3)
    run(opt, 9)
    clone = make_optimizer("bo-prior", get_profile("paper"), seed=3)
    for x, y in zip(opt.X, opt.y, strict=True):
        clone.tell(x, y)
    assert np.array_equal(clone.ask(), opt.ask())


def test_bo_without_prior_starts_with_ten_random_gaits_and_with_prior_none():
    bo = make_optimizer("bo", get_profile("paper"), seed=1)
    rs = RandomSearch(1)
    for _ in range(10):
        x = bo.ask()
        assert np.array_equal(x, rs.ask())
        bo.tell(x, 1.0)
        rs.tell(x, 1.0)
    assert not np.array_equal(bo.ask(), rs.ask())
    assert make_optimizer("bo-prior", get_profile("paper"), seed=1).n_init == 0


def test_prior_sends_the_first_trial_to_a_corner():
    x = make_optimizer("bo-prior", get_profile("paper"), seed=0).ask()
    assert set(np.round(x, 6)) <= {0.0, 1.0}


def test_learning_finds_the_corner_optimum():
    opt = make_optimizer("bo-prior", get_profile("paper"), seed=0)
    run(opt, 30)
    _, best = opt.best()
    assert best > 13.0


@pytest.mark.parametrize(
    "x,y,message",
    [
        ([0.5, 0.5], 1.0, "shape"),
        ([[0.5, 0.5, 0.5]], 1.0, "shape"),
        ([0.5, 0.5, 1.5], 1.0, r"\[0, 1\]"),
        ([0.5, -0.1, 0.5], 1.0, r"\[0, 1\]"),
        ([0.5, float("nan"), 0.5], 1.0, "finite"),
        ([0.5, 0.5, 0.5], float("nan"), "finite"),
        ([0.5, 0.5, 0.5], float("inf"), "finite"),
        ([0.5, 0.5, 0.5], "3", "real number"),
        ([0.5, 0.5, 0.5], True, "real number"),
    ],
)
def test_bad_tell_raises_and_records_nothing(x, y, message):
    opt = make_optimizer("bo-prior", get_profile("paper"), seed=0)
    opt.tell([0.1, 0.2, 0.3], 1.0)
    before = opt.ask()
    with pytest.raises(ValueError, match=message):
        opt.tell(x, y)
    assert opt.n_observations == 1 and opt.n_discarded == 0
    assert np.array_equal(opt.ask(), before)


def test_bad_construction():
    with pytest.raises(ValueError, match="seed"):
        RandomSearch(-1)
    with pytest.raises(ValueError, match="bo-prior, bo, random"):
        make_optimizer("cmaes", get_profile("paper"), 0)
    with pytest.raises(ValueError, match="3 motors"):
        BayesOpt(get_profile("paper"), prior=True, seed=0, dim=2)


def test_modern_fits_hyperparameters_once_it_has_data():
    opt = make_optimizer("bo", get_profile("modern"), seed=0)
    run(opt, 12)
    gp = opt.model()
    assert gp.kernel.length.shape == (3,)
    assert not np.allclose(gp.kernel.length, get_profile("modern").length_scale)


def test_marginal_likelihood_gradient_and_value():
    from tensegrity.learn.fit import negative_lml
    from tensegrity.learn.gp import GaussianProcess, SquaredExponential
    from tensegrity.learn.means import ConstantMean

    rng = np.random.default_rng(3)
    X, y = rng.uniform(size=(12, 3)), rng.normal(size=12)
    r = y - 0.2
    diff2 = (X[:, None, :] - X[None, :, :]) ** 2
    theta = np.log([0.2, 0.5, 0.9, 1.3, 0.01])
    value, grad, _ = negative_lml(theta, diff2, r, 1e-8)
    gp = GaussianProcess(SquaredExponential(np.exp(theta[:3]), 1.3), ConstantMean(0.2), 0.01)
    assert value == pytest.approx(-gp.fit(X, y).log_marginal_likelihood(), rel=1e-9)
    h = 1e-6
    for k in range(5):
        e = np.zeros(5)
        e[k] = h
        fd = (
            negative_lml(theta + e, diff2, r, 1e-8)[0] - negative_lml(theta - e, diff2, r, 1e-8)[0]
        ) / (2 * h)
        assert grad[k] == pytest.approx(fd, rel=1e-5, abs=1e-7)
