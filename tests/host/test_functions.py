import numpy as np
import pytest
from scipy.optimize import minimize
from tensegrity.learn.functions import FUNCTIONS, get_function, hartmann3


@pytest.mark.parametrize("name", list(FUNCTIONS))
def test_stated_optimum_is_the_maximum(name):
    f = FUNCTIONS[name]
    assert f.fn(np.array(f.best_x))[0] == pytest.approx(f.best_value, abs=1e-4)
    axis = np.linspace(0, 1, 41)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    values = f.fn(grid)
    start = grid[values.argmax()]
    res = minimize(lambda x: -f.fn(x)[0], start, bounds=[(0, 1)] * 3, method="L-BFGS-B")
    assert -res.fun == pytest.approx(f.best_value, abs=1e-4)
    assert values.max() <= f.best_value + 1e-9


def test_hartmann3_is_the_standard_function_negated():
    assert hartmann3(np.array([0.114614, 0.555649, 0.852547]))[0] == pytest.approx(
        3.86278, abs=1e-5
    )


def test_corners_has_its_optima_near_corners():
    f = get_function("corners")
    assert f.fn(np.array([0.0, 0.0, 1.0]))[0] == pytest.approx(10.0, abs=1e-6)
    assert f.fn(np.array([0.5, 0.5, 0.5]))[0] < 1.0


def test_unknown_function():
    with pytest.raises(
        ValueError, match="unknown test function 'bogus'; allowed: hartmann3, corners"
    ):
        get_function("bogus")


def test_the_real_world_families_are_what_they_say():
    import itertools

    from tensegrity.learn.functions import damaged_corners, narrow_peak, one_right_corner

    corners = np.array(list(itertools.product((0.0, 1.0), repeat=3)))
    grid = np.random.default_rng(0).uniform(size=(4000, 3))
    for seed in range(10):
        f = damaged_corners(seed)
        at = np.array([f(c) for c in corners])
        assert f(np.array([0.0, 1.0, 0.0])) < 3.0  # the intact robot's best corner, poor
        assert 6.5 < at.max() < 8.0  # one corner worth about 7, below the edge's 10.5
        assert max(f(x) for x in grid) < 11.2
        g = one_right_corner(seed)
        at = np.sort([g(c) for c in corners])
        assert at[-1] > 9.9 and at[-2] < 2.0
        h = narrow_peak(seed)
        values = np.array([h(x) for x in grid])
        assert 0.6 < np.median(values) < 1.4 and (values > 5).mean() < 0.01
