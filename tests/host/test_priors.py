"""A prior that can be wrong: the fitted weight, the variance floor, maps and earlier runs."""

import json
import subprocess
import sys

import numpy as np
import pytest
from tensegrity.learn import get_profile, make_optimizer
from tensegrity.learn.fit import fit_hyperparameters, negative_lml, refit_point
from tensegrity.learn.functions import corners, get_function, hartmann3, poor_corners
from tensegrity.learn.gp import Matern52
from tensegrity.learn.means import ConstantMean, corner_points, corner_prior
from tensegrity.learn.priors import PriorData, PriorError, load_map, save_map
from tensegrity.sim.models import DEFAULT_MODEL


def learn(algorithm, profile, fn, n=30, seed=0, **kw):
    """n data trials (a value held back as far above the rest is re-measured: not a trial)."""
    opt = make_optimizer(algorithm, get_profile(profile), seed, **kw)
    while opt.n_observations < n:
        x = opt.ask()
        opt.tell(x, float(fn(x[None])[0]))
    return opt


def test_residuals_sharing_an_offset_keep_their_variance():
    # y = the prior + 0.1 everywhere: var(y - prior) is 0, its scale is not
    p = get_profile("modern")
    from tensegrity.learn.gp import SquaredExponential

    prior = corner_prior(SquaredExponential(p.length_scale, 1.0), 0.3, 0.0, 0.05, 0.05)
    X = np.random.default_rng(0).uniform(size=(12, 3))
    y = prior(X) + 0.1
    kernel, noise, _ = fit_hyperparameters(X, y, prior, 1e-8)
    assert kernel.variance >= 1e-2 * 0.1**2 * 0.99


def test_modern_with_the_prior_leaves_the_corners_where_they_are_not_best():
    best = []
    for seed in range(5):
        opt = learn("bo-prior", "modern", hartmann3, seed=seed)
        assert len({tuple(np.round(x, 3)) for x in opt.X}) > 15  # not cycling the 8 corners
        weight, _ = opt.prior_weights
        assert weight < 0.5  # the corner prior, wrong here, was given little weight or none
        best.append(opt.y.max())
    assert np.median(best) > 3.8  # of 3.86


def test_modern_with_the_prior_trusts_it_where_it_is_right():
    opt = learn("bo-prior", "modern", corners, seed=1)
    assert opt.y.max() > 13.5
    weight, _ = opt.prior_weights
    assert weight > 0.5


def test_a_fit_whose_starts_all_fail_says_so(monkeypatch):
    import tensegrity.learn.fit as fit

    monkeypatch.setattr(fit, "negative_lml", lambda theta, *a, **k: (fit.FAILED, theta * 0, None))
    X = np.random.default_rng(0).uniform(size=(8, 3))
    assert fit_hyperparameters(X, corners(X) * 0.03, ConstantMean(0.1), 1e-8) is None
    opt = learn("bo", "modern", corners, n=12)
    assert opt.failed_fits > 0 and opt.X.shape == (12, 3)  # it went on with the fixed values


def test_matern_marginal_likelihood_gradient_with_the_weights_profiled_out():
    rng = np.random.default_rng(4)
    X, y = rng.uniform(size=(14, 3)), rng.normal(size=14)
    diff2 = (X[:, None, :] - X[None, :, :]) ** 2
    H = np.column_stack([rng.normal(size=14), np.ones(14)])
    prior = (np.array([1.0, 0.0]), np.array([1.0, 4.0]))
    theta = np.log([0.3, 0.6, 1.1, 0.8, 0.02])
    for kind in ("se", "matern52"):
        value, grad, beta = negative_lml(theta, diff2, y, 1e-8, H, prior, kind)
        for k in range(5):
            e = np.eye(5)[k] * 1e-6
            hi = negative_lml(theta + e, diff2, y, 1e-8, H, prior, kind)[0]
            lo = negative_lml(theta - e, diff2, y, 1e-8, H, prior, kind)[0]
            assert grad[k] == pytest.approx((hi - lo) / 2e-6, rel=1e-5, abs=1e-7)
    k = Matern52(np.array([0.3, 0.5, 0.8]), 1.3)
    A, B = rng.uniform(size=(4, 3)), rng.uniform(size=(5, 3))
    K, G = k.with_grad(A, B)
    fd = np.stack([(k(A + e, B) - k(A - e, B)) / 2e-6 for e in np.eye(3) * 1e-6], -1)
    assert np.abs(G - fd).max() < 1e-7 and np.allclose(K, k(A, B))


def test_refits_are_spaced_and_a_rebuilt_optimizer_suggests_the_same():
    points = sorted({refit_point(n) for n in range(5, 60)})
    assert points[:6] == [5, 6, 7, 8, 9, 10] and refit_point(30) == 29 and refit_point(28) == 25
    opt = learn("bo-prior", "modern", corners, n=23, seed=2)
    clone = make_optimizer("bo-prior", get_profile("modern"), 2)
    for x, y in zip(opt.X, opt.y, strict=True):
        clone.tell(x, y, judged=True)  # the data as data (the values held back are not)
    assert np.array_equal(clone.ask(), opt.ask())


def test_the_paper_profiles_are_as_they_were():
    paper, authors = get_profile("paper"), get_profile("authors-2018")
    for p in (paper, authors):
        assert not p.fit_prior_weight and p.kernel == "se" and not p.corners_first
    assert (paper.length_scale, paper.kappa, paper.noise_var, paper.n_init_prior) == (
        0.15,
        0.2,
        0.01,
        0,
    )


def _paper_ucb(X_obs, y_obs, prior: bool):
    """The paper's printed acquisition, written out from its Methods with no package code:
    k = exp(-||x - x'||^2 / beta^2), beta = 0.15, noise 0.01, the mean the prior GP through
    the 8 corners (0.3) and the centre (0) or the constant 0.05, UCB = mu + 0.2 sigma_t with
    sigma_t^2 including the noise; speeds in metres per 3-s trial (0.03 per cm/s)."""
    beta, noise, kappa = 0.15, 0.01, 0.2

    def k(A, B):
        return np.exp(-((A[:, None, :] - B[None, :, :]) ** 2).sum(-1) / beta**2)

    P = np.array([[i, j, m] for i in (0, 1) for j in (0, 1) for m in (0, 1)] + [[0.5] * 3], float)
    a_prior = np.linalg.solve(k(P, P) + 1e-8 * np.eye(9), np.r_[np.full(8, 0.3), 0.0])

    def mean(X):
        return k(X, P) @ a_prior if prior else np.full(len(X), 0.05)

    y = np.asarray(y_obs) * 0.03
    K = k(X_obs, X_obs) + (noise + 1e-8) * np.eye(len(y))
    alpha = np.linalg.solve(K, y - mean(X_obs))

    def ucb(X):
        X = np.atleast_2d(X)
        ks = k(X, X_obs)
        var = 1.0 - np.einsum("ij,ji->i", ks, np.linalg.solve(K, ks.T))
        return mean(X) + ks @ alpha + kappa * np.sqrt(np.maximum(var, 0.0) + noise)

    return ucb


def test_the_paper_profiles_are_the_paper_s_numbers():
    # what priors and modern must not have moved: the printed settings, exactly
    p = get_profile("paper")
    assert (p.length_scale, p.signal_var, p.noise_var, p.kappa) == (0.15, 1.0, 0.01, 0.2)
    assert (p.ucb_includes_noise, p.constant_mean, p.kernel, p.y_scale) == (True, 0.05, "se", 0.03)
    assert (p.prior_corner_value, p.prior_centre_value, p.prior_noise_var) == (0.3, 0.0, 0.0)
    assert (p.n_init_no_prior, p.n_init_prior, p.maximiser) == (10, 0, "sobol-lbfgsb")
    assert not (p.fit_hyperparameters or p.fit_prior_weight or p.corners_first)
    a = get_profile("authors-2018")
    assert a.length_scale == pytest.approx(0.15 * 2**0.5, rel=1e-15)
    assert (a.noise_var, a.prior_noise_var, a.prior_constant, a.kappa) == (0.5, 0.05, 0.05, 0.2)
    assert (a.ucb_includes_noise, a.maximiser, a.fit_hyperparameters) == (False, "cmaes", False)


@pytest.mark.parametrize("key", ["paper bo-prior", "paper bo"])
def test_the_paper_profiles_suggest_as_well_as_they_did_before_the_priors_came(key):
    """The stored suggestions were made before the priors and modern came. Replaying the same
    data, the suggestion of today must be worth as much under the paper's acquisition (written
    out above, independently of the package) as the stored one, and the package's acquisition
    must be that formula.

    Not pinned: the suggestion's coordinates. They come out of L-BFGS-B on a smooth acquisition
    whose optimum can lie on a flat ridge; another BLAS or scipy moves them by ~1e-3 (seen:
    6e-4 between numpy/scipy builds) while the value moves by ~H d^2 / 2 ~ 1e-6. The value
    tolerance, 2e-5 model units, is 1e-4 of the acquisition's range here (about 0.2): far
    below any difference between a good and a worse suggestion, far above what the optimiser's
    stopping tolerance leaves."""
    from pathlib import Path

    stored = json.loads(
        (Path(__file__).parent / "data" / "paper_profile_suggestions.json").read_text()
    )["suggestions"][key]
    fns = {"bo-prior": corners, "bo": hartmann3}
    profile, algorithm = key.split()
    opt = make_optimizer(algorithm, get_profile(profile), 3)
    checked = 0
    probe = np.random.default_rng(0).uniform(size=(64, 3))
    for x_then in map(np.array, stored):
        x = opt.ask()
        if opt.n_observations < opt.n_init:
            # seeded uniform draws: exact (stored to 9 decimals)
            np.testing.assert_allclose(x, x_then, rtol=0, atol=5e-10)
        elif opt.n_observations >= 2:
            ucb = _paper_ucb(opt.X, opt.y, algorithm == "bo-prior")
            # the arithmetic: exact up to rounding
            np.testing.assert_allclose(opt.acquisition().value(probe), ucb(probe), rtol=1e-9)
            assert ucb(x)[0] >= ucb(x_then)[0] - 2e-5, (key, x, x_then)
            checked += 1
        opt.tell(x_then, float(fns[algorithm](x_then[None])[0]))  # the same data as then
    assert checked >= 3


def map_of(fn, n=40, noise=0.5) -> PriorData:
    X = np.random.default_rng(9).uniform(size=(n, 3))
    return PriorData("test", X, fn(X), noise)


def test_a_map_round_trips_and_bad_maps_are_named(tmp_path):
    data = map_of(corners)
    path = save_map(data, tmp_path / "m.json")
    back = load_map(path)
    assert np.allclose(back.X, data.X, atol=1e-6) and np.allclose(back.speeds, data.speeds, 1e-4)
    (tmp_path / "bad.json").write_text(json.dumps({"format": "x"}))
    with pytest.raises(PriorError, match="not a prior map"):
        load_map(tmp_path / "bad.json")


def test_a_map_that_fits_helps_and_one_that_does_not_costs_little():
    fitting = map_of(corners).mean(get_profile("modern"))
    wrong = map_of(lambda X: -corners(X)).mean(get_profile("modern"))
    right = learn("bo-prior", "modern", corners, n=15, prior_mean=fitting)
    misled = learn("bo-prior", "modern", corners, n=30, prior_mean=wrong)
    assert right.y.max() > 13.0  # found within 15 trials
    assert right.prior_weights[0] > 0.5 and misled.prior_weights[0] < 0.3
    assert misled.y.max() > 10.0  # a prior pointing away was overcome


def cli(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "tensegrity", *args], capture_output=True, text=True, timeout=timeout
    )


def test_learn_with_a_map_and_from_an_earlier_run_and_resume_without_them(tmp_path):
    mp = save_map(map_of(corners), tmp_path / "map.json")
    a = tmp_path / "a"
    p = cli(
        "learn",
        "--robot",
        "function:corners",
        "--trials",
        "8",
        "--seed",
        "1",
        "--prior",
        str(mp),
        "--profile",
        "modern",
        "--out",
        str(a),
        "--quiet",
        "--no-plot",
    )
    assert p.returncode == 0, p.stderr
    info = json.loads((a / "run.json").read_text())
    assert info["settings"]["prior"] == str(mp) and info["prior"]["gaits"] == 40
    assert (a / "prior.json").exists()
    mp.unlink()  # the run keeps its own copy of the prior
    p = cli("learn", "--resume", str(a), "--trials", "10", "--quiet", "--no-plot")
    assert p.returncode == 0, p.stderr
    b = tmp_path / "b"
    p = cli(
        "learn",
        "--robot",
        "function:hartmann3",
        "--trials",
        "6",
        "--seed",
        "2",
        "--prior-from",
        str(a),
        "--out",
        str(b),
        "--quiet",
        "--no-plot",
    )
    assert p.returncode == 0, p.stderr
    prior = json.loads((b / "prior.json").read_text())
    assert len(prior["x"]) == 10 and prior["source"].startswith("run:")
    p = cli(
        "learn",
        "--robot",
        "function:corners",
        "--algorithm",
        "bo",
        "--prior-from",
        str(a),
        "--out",
        str(tmp_path / "c"),
    )
    assert p.returncode != 0 and "needs --algorithm bo-prior" in p.stderr
    p = cli(
        "learn",
        "--robot",
        "function:corners",
        "--prior",
        str(tmp_path / "none.json"),
        "--out",
        str(tmp_path / "d"),
    )
    assert p.returncode != 0 and "no such map file" in p.stderr


def test_a_campaign_condition_learns_from_another_conditions_run(tmp_path):
    from tensegrity.experiments.campaign import CampaignError, parse_campaign
    from tensegrity.experiments.runner import CampaignRun, default_executor

    data = {
        "name": "resilience",
        "replicates": 2,
        "trials": 6,
        "remeasure": 0,
        "condition": [
            {
                "name": "after",
                "robot": "function:corners",
                "prior_from": "before",
                "profile": "modern",
            },
            {"name": "before", "robot": "function:corners", "profile": "modern"},
        ],
    }
    run = CampaignRun.create(parse_campaign(data), tmp_path / "c")
    with default_executor(2) as ex:
        run.run(ex)
    for rep in range(2):
        prior = json.loads((run.directory / f"runs/after/rep{rep:03d}/prior.json").read_text())
        assert prior["source"].endswith(f"before/rep{rep:03d}")
    bad = {**data, "condition": [{"name": "x", "robot": "function:corners", "prior_from": "y"}]}
    with pytest.raises(CampaignError, match="prior_from must name another condition"):
        parse_campaign(bad)


def test_get_function_knows_the_benchmark_functions():
    for name in ("branin", "ackley3", "rosenbrock3", "levy3", "far"):
        f = get_function(name)
        assert f.fn(np.array([f.best_x]))[0] == pytest.approx(f.best_value, abs=1e-4)


def test_sim_map_writes_a_map_learn_can_use_and_refuses_bad_output(tmp_path):
    out = tmp_path / "damaged.json"
    p = cli(
        "sim", "map", "--robot", "sim:damaged", "--points", "2", "--seeds", "2", "--out", str(out)
    )
    assert p.returncode == 0, p.stderr
    data = load_map(out)
    assert data.source == f"sim:damaged@{DEFAULT_MODEL}" and len(data.speeds) == 8 + 1 + 2
    assert np.all(data.speeds >= 0) and data.speeds.max() > 0.5 and data.noise_cm_s > 0
    np.testing.assert_array_equal(data.X[:8].sum(1) % 1, 0)  # the corners come first
    assert "wrote" in p.stdout and "seed-to-seed spread" in p.stdout
    p = cli("sim", "map", "--out", str(out))
    assert p.returncode == 1 and "exists" in p.stderr and "Traceback" not in p.stderr
    for bad, said in [
        (["--out", str(tmp_path / "none" / "m.json")], "does not exist"),
        (["--out", str(tmp_path / "m.txt")], "a .json file"),
        (["--robot", "function:corners", "--out", str(tmp_path / "f.json")], "sim:VARIANT"),
        (["--points", "0", "--out", str(tmp_path / "g.json")], "--points"),
    ]:
        p = cli("sim", "map", *bad)
        assert p.returncode in (1, 2) and said in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["damaged.json"]


def test_a_simulated_map_is_made_once_per_model_and_cached(tmp_path, monkeypatch):
    from tensegrity.learn import priors

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    first = priors.simulated_map("sim:rigid", points=1, seeds=1)
    cached = list((tmp_path / "tensegrity" / "maps").iterdir())
    assert len(cached) == 1 and cached[0].name.startswith(f"rigid-{DEFAULT_MODEL}-")
    calls = []
    monkeypatch.setattr(priors, "save_map", lambda *a: calls.append(a))
    again = priors.simulated_map("sim:rigid", points=1, seeds=1)
    assert calls == [] and again.source == first.source
    np.testing.assert_allclose(again.speeds, first.speeds, atol=1e-4)
    other = priors.simulated_map("sim:rigid@v1", points=1, seeds=1)
    assert other.source == "sim:rigid@v1" and len(calls) == 1


def test_modern_tries_a_maps_best_gaits_before_trusting_it():
    X = np.random.default_rng(4).uniform(size=(40, 3))
    X[0], X[1], X[2] = [0.9, 0.1, 0.1], [0.85, 0.15, 0.1], [0.1, 0.2, 0.9]
    speeds = np.full(40, 1.0)
    speeds[:3] = [9.0, 8.5, 7.0]  # the second is too close to the first to be a claim of its own
    data = PriorData("test", X, speeds, 0.2)
    profile = get_profile("modern")
    opt = make_optimizer("bo-prior", profile, 0, prior_mean=data.mean(profile))
    told = []
    for _ in range(profile.n_init_prior + 2):
        x = opt.ask()
        told.append(x)
        opt.tell(x, 1.0)
    np.testing.assert_allclose(told[profile.n_init_prior], X[0])
    np.testing.assert_allclose(told[profile.n_init_prior + 1], X[2])


@pytest.mark.parametrize("profile", ["modern", "paper", "authors-2018"])
@pytest.mark.parametrize("algorithm", ["bo", "bo-prior"])
@pytest.mark.parametrize("big", [1e200, 1e308])
def test_finite_but_huge_values_are_standardised_not_a_crash(profile, algorithm, big):
    # LinAlgError (singular matrix) in the modern fit, IndexError in the paper's maximiser
    opt = make_optimizer(algorithm, get_profile(profile), 1)
    rng = np.random.default_rng(1)
    for _ in range(12):
        x = opt.ask()
        assert x.shape == (3,) and np.all((x >= 0) & (x <= 1))
        opt.tell(x, float(rng.uniform(0, big)))
    x = opt.ask()
    assert np.all(np.isfinite(x)) and np.all((x >= 0) & (x <= 1))


def test_a_robot_s_speeds_are_modelled_as_before_the_standardisation():
    from tensegrity.learn.values import SAFE_MAGNITUDE, data_scale

    assert data_scale(np.array([0.0, 0.3, -0.6])) == 1.0  # metres per trial: untouched
    s = data_scale(np.array([3e306]))
    assert s > 1 and 3e306 / s <= SAFE_MAGNITUDE and np.log2(s) == int(np.log2(s))


@pytest.mark.parametrize("value", [0.0, 5.0])
def test_every_value_equal_explores_instead_of_repeating_the_told_gaits(value):
    # with all values alike the fitted model is flat: the 8 told corners came back 20 in 20
    from tensegrity.learn.means import corner_points

    repeats = 0
    for seed in range(4):
        opt = make_optimizer("bo", get_profile("modern"), seed)
        for c in corner_points(3):
            opt.tell(c, value)
        for _ in range(6):
            x = opt.ask()
            repeats += any(np.abs(x - q).max() < 1e-3 for q in opt.X)
            opt.tell(x, value)
    assert repeats == 0


def test_claims_the_data_contradict_are_not_offered_at_any_size_of_data():
    # "claims first" offered an untried corner whatever the data said, even at 500 observations
    f = poor_corners(3)
    opt = make_optimizer("bo-prior", get_profile("modern"), 0)
    for x in np.random.default_rng(0).uniform(size=(40, 3)):
        opt.tell(x, f(x))
    x = opt.ask()
    assert opt.prior_weights[0] < 0.5
    assert not any(np.abs(x - c).max() < 1e-9 for c in corner_points(3))


def test_a_prior_the_data_contradict_is_dropped_and_costs_little():
    # two poor corners tried, the others left: BO without prior from there on
    f = poor_corners(5)
    noise = np.random.default_rng(5)
    opt = make_optimizer("bo-prior", get_profile("modern"), 5)
    for _ in range(30):
        x = opt.ask()
        opt.tell(x, f(x) + noise.normal(0, 1.0))
    corners_tried = sum(any(np.abs(x - c).max() < 1e-9 for c in corner_points(3)) for x in opt.X)
    assert corners_tried < 8
    assert not opt.prior_credible() and opt.prior_weights == (0.0, 0.0)


def test_the_poor_corner_landscapes_are_what_they_say():
    for seed in range(40):
        f = poor_corners(seed)
        assert max(f(c) for c in corner_points(3)) <= 2.0
        X = np.random.default_rng(seed).uniform(size=(4000, 3))
        assert max(f(x) for x in X) > 6.0


def test_the_low_tail_is_compressed_and_the_top_left_as_it_is():
    from tensegrity.learn.values import compress_low_tail

    y = np.array([-308.1, -308.1, -45.0, -20.0, -12.5, -7.0, -3.2, -1.1, -0.9, -0.4])
    w = compress_low_tail(y)
    q25, q75 = np.percentile(y, [25, 75])
    np.testing.assert_array_equal(w[y >= q25], y[y >= q25])  # the top three quarters untouched
    assert np.all(np.diff(w[np.argsort(y)]) >= 0)  # the order kept
    assert -150.0 < w.min() < w[2] < y.max()  # -308 brought near the others
    # slope 1 at the quartile: values just below it barely move
    near = compress_low_tail(np.r_[y, q25 - 1e-6 * (q75 - q25)])[-1]
    assert near == pytest.approx(q25 - 1e-6 * (q75 - q25), rel=1e-9)
    # few values, all alike, a zero spread, huge values: finite, and untouched where nothing
    # lies below the quartile
    for same in (np.array([1.0, 2.0, 3.0]), np.full(6, 4.0), np.array([5.0] * 6 + [1e300])):
        np.testing.assert_array_equal(compress_low_tail(same), same)
    zero_iqr = compress_low_tail(np.array([2.0] * 8 + [-1e6]))
    assert np.all(np.isfinite(zero_iqr)) and zero_iqr[-1] < 2.0
    huge = compress_low_tail(np.array([-3e306, -1e306, 0.0, 1e306, 3e306]))
    assert np.all(np.isfinite(huge)) and huge[0] < huge[1] < 0.0


def test_modern_models_the_warped_values_and_the_paper_profiles_the_raw_ones():
    from tensegrity.learn.values import compress_low_tail

    f = get_function("branin").fn
    X = np.random.default_rng(1).uniform(size=(12, 3))
    X[3], X[4] = [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]  # Branin's worst corner, twice
    for profile, warped in (("modern", True), ("paper", False), ("authors-2018", False)):
        opt = make_optimizer("bo", get_profile(profile), 0)
        for x in X:
            opt.tell(x, float(f(x[None])[0]))
        y = opt.y * get_profile(profile).y_scale
        model = opt.model()
        if warped:  # and divided by their spread: the fitted profiles' model has no unit
            np.testing.assert_allclose(model.y * opt.model_scale, compress_low_tail(y), 1e-14)
        else:
            np.testing.assert_array_equal(model.y, y)


def test_two_terrible_trials_do_not_blur_the_top_of_the_model():
    # Branin's corner (0, 0) is 300 below its optimum: told among the first trials, it set the
    # model's variance and noise floor, and BO then ended at a median -0.79 instead of -0.47
    f = get_function("branin").fn
    ends = []
    for seed in range(6):
        opt = make_optimizer("bo", get_profile("modern"), seed)
        for i in range(30):
            x = np.array([0.0, 0.0, float(i == 4)]) if i in (3, 4) else opt.ask()
            opt.tell(x, float(f(x[None])[0]))
        ends.append(opt.y.max())
    assert np.median(ends) > -0.5  # the optimum: -0.398


def test_an_exact_function_s_best_gait_is_not_measured_again_and_again():
    # a wrong map dropped, the model confident and its noise at the floor: the best gait of a
    # noise-free function came back 17 times in 30; re-measuring an exact value teaches nothing
    wrong = map_of(lambda X: -corners(X)).mean(get_profile("modern"))
    opt = learn("bo-prior", "modern", corners, n=30, prior_mean=wrong)
    from collections import Counter

    counts = Counter(tuple(np.round(x, 6)) for x in opt.X)
    assert max(counts.values()) <= 2 and opt.y.max() > 9.9  # and a good corner found


@pytest.mark.parametrize("algorithm", ["bo", "bo-prior"])
@pytest.mark.parametrize("function", ["corners", "hartmann3"])
def test_the_modern_profile_gives_the_same_gaits_in_any_unit(algorithm, function):
    # an absolute variance floor pinned the kernel at 535x the data's variance in values
    # around 1e-3: the run reached 0.30 of the optimum, against 0.99 in cm/s
    fn = get_function(function).fn
    runs = {}
    for unit in (1.0, 1e-3, 10.0, 1e3):
        opt = make_optimizer(algorithm, get_profile("modern"), 2)
        for _ in range(24):
            x = opt.ask()
            opt.tell(x, unit * float(fn(x[None])[0]))
        runs[unit] = opt
    ref = runs[1.0]
    for unit, opt in runs.items():
        # the same gaits to the acquisition maximiser's tolerance (its L-BFGS-B stops within
        # about 1e-5 of the optimum, and rounding in the data moves where)
        assert np.abs(opt.X - ref.X).max() < 1e-2, unit
        assert opt.y.max() / unit == pytest.approx(ref.y.max(), rel=1e-3)
        if algorithm == "bo-prior":
            assert opt.prior_weights[0] == pytest.approx(ref.prior_weights[0], rel=1e-3, abs=1e-6)


def glitched(fn, at, value=1e6):
    """fn's values, with one reading of `value` at attempt `at` (a tracker that jumped)."""
    count = [0]

    def f(x):
        count[0] += 1
        return value if count[0] == at else float(fn(np.asarray(x)[None])[0])

    return f


@pytest.mark.parametrize("profile", ["modern", "paper"])
@pytest.mark.parametrize("at", [5, 12, 25])
def test_one_glitch_does_not_steer_the_run(profile, at):
    # a single 1e6 cm/s at trial 5 left recommended gaits worth 4.9 of 9 with estimates near
    # 3.9e4 cm/s: a value far above every other is held back and its gait re-run
    from tensegrity.learn.optimizer import recommend

    clean = learn("bo-prior", profile, corners, seed=3)
    f = glitched(corners, at)
    opt = make_optimizer("bo-prior", get_profile(profile), 3)
    attempts = 0
    while opt.n_observations < 30:
        x = opt.ask()
        attempts += 1
        opt.tell(x, f(x))
    assert attempts == 31 and opt.y.max() < 20  # one re-run; the glitch is not data
    assert len(opt.suspects) == 1 and opt.suspects[0].value == 1e6
    assert opt.suspects[0].confirmed is False and opt.suspects[0].remeasured < 20
    rec = recommend(opt, get_profile(profile))
    assert rec.estimate < 20 and float(corners(rec.x[None])[0]) > 12.0
    # the model learnt as if the glitch had never been: the same best gait as the clean run
    assert opt.y.max() == pytest.approx(clean.y.max(), abs=1.0)


def test_a_true_narrow_peak_is_confirmed_by_its_re_run():
    # a plateau with one narrow peak: the first reading on the peak is far above the rest;
    # its re-run agrees, and is data
    peak = np.array([0.7, 0.2, 0.6])

    def f(x):
        return 1.0 + 0.05 * float(np.sum(x)) + 9.0 * float(np.abs(x - peak).max() < 0.02)

    opt = make_optimizer("bo", get_profile("modern"), 0)
    for x in np.random.default_rng(0).uniform(size=(8, 3)):
        opt.tell(x, f(x))
    opt.tell(peak, f(peak))
    assert opt.n_observations == 8 and np.array_equal(opt.ask(), peak)  # held, re-run asked
    opt.tell(peak, f(peak) - 0.3)
    assert opt.n_observations == 9 and opt.y[-1] == pytest.approx(f(peak) - 0.3)
    assert opt.suspects[0].confirmed is True
    opt.tell(peak + 0.001, f(peak))  # the peak known now: no longer far above
    assert opt.n_observations == 10


def test_a_glitch_on_the_re_run_of_a_true_peak_is_held_in_its_turn():
    peak = np.array([0.3, 0.3, 0.3])
    opt = make_optimizer("bo", get_profile("modern"), 0)
    for x in np.random.default_rng(1).uniform(size=(8, 3)):
        opt.tell(x, 1.0 + 0.1 * float(x[0]))
    for value, data in ((10.0, 8), (1e6, 8), (9.8, 9)):
        assert opt.will_hold(peak, value) == (data == 8)
        opt.tell(peak, value)
        assert opt.n_observations == data
    assert opt.y[-1] == 9.8 and opt.y.max() < 11
    assert [s.confirmed for s in opt.suspects] == [False, True]


def test_a_value_held_and_its_re_run_replay_alike():
    f = glitched(corners, 6)
    opt = make_optimizer("bo-prior", get_profile("modern"), 4)
    told = []
    while opt.n_observations < 14:
        x = opt.ask()
        y = f(x)
        told.append((x, y))
        opt.tell(x, y)
    again = make_optimizer("bo-prior", get_profile("modern"), 4)
    for x, y in told:
        again.tell(x, y)
    np.testing.assert_array_equal(again.X, opt.X)
    np.testing.assert_array_equal(again.ask(), opt.ask())
    assert [(tuple(s.x), s.value, s.remeasured, s.confirmed) for s in again.suspects] == [
        (tuple(s.x), s.value, s.remeasured, s.confirmed) for s in opt.suspects
    ]
    assert any(s.value == 1e6 and s.confirmed is False for s in opt.suspects)


def test_no_gait_is_measured_more_than_three_times_where_the_noise_does_not_say_so():
    # a damaged-robot-like landscape (the best gait on an edge 0.35 from a corner worth 7):
    # modern with the prior measured that corner 10 or more times in 13 of 20 seeds
    from tensegrity.learn.functions import damaged_corners

    ends = []
    for seed in range(4):
        f = damaged_corners(seed)
        noise = np.random.default_rng(seed)
        opt = make_optimizer("bo-prior", get_profile("modern"), seed)
        while opt.n_observations < 30:
            x = opt.ask()
            opt.tell(x, f(x) + noise.normal(0, 0.5))
        _, counts = np.unique(opt.X, axis=0, return_counts=True)
        assert counts.max() <= 3, seed
        ends.append(f(opt.X[int(np.argmax(opt.y))]))
    assert np.median(ends) > 10.0  # of 10.5-11


def test_a_fourth_measurement_needs_measurements_noisier_than_the_model_believes():
    from tensegrity.learn.gp import GaussianProcess
    from tensegrity.learn.optimizer import repeat_justified

    X = np.vstack(
        [np.random.default_rng(0).uniform(size=(10, 3)), np.tile([0.5, 0.5, 0.5], (3, 1))]
    )
    same = np.r_[np.zeros(10, bool), np.ones(3, bool)]
    kernel = Matern52(0.3, 1.0)
    for spread, justified in ((0.01, False), (1.0, True)):
        y = np.r_[np.zeros(10), 1.0 + spread * np.array([-1.0, 0.0, 1.0])]
        gp = GaussianProcess(kernel, ConstantMean(0.0), noise_var=0.01).fit(X, y)
        assert repeat_justified(gp, same) is justified
