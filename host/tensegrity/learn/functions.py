"""Built-in test functions, to check the optimiser on its own (all maximised over [0, 1]^3)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

_H3_ALPHA = np.array([1.0, 1.2, 3.0, 3.2])
_H3_A = np.array([[3.0, 10, 30], [0.1, 10, 35], [3.0, 10, 30], [0.1, 10, 35]])
_H3_P = 1e-4 * np.array(
    [[3689, 1170, 2673], [4699, 4387, 7470], [1091, 8732, 5547], [381, 5743, 8828]]
)


def hartmann3(X: np.ndarray) -> np.ndarray:
    """Negated Hartmann-3: maximum 3.86278 at (0.114614, 0.555649, 0.852547)."""
    X = np.atleast_2d(X)
    inner = ((X[:, None, :] - _H3_P[None]) ** 2 * _H3_A[None]).sum(-1)
    return (np.exp(-inner) * _H3_ALPHA).sum(-1)


_CORNER_BUMPS = (
    # (centre, height in cm/s, width): the paper's best region near {-90%, +100%, -90%},
    # a second, lower optimum near {-100%, -100%, +100%}
    (np.array([0.05, 1.0, 0.05]), 12.0, 0.25),
    (np.array([0.0, 0.0, 1.0]), 8.0, 0.25),
)


def corners(X: np.ndarray) -> np.ndarray:
    """A robot-like landscape in cm/s: optima near two motor-speed corners, little elsewhere.

    Maximum 13.82 at (0.0453, 1, 0.0453), a second optimum of 10 at (0, 0, 1). A gentle
    bowl (0.5 cm/s at the centre up to 2 at the corners) stands for the motion any strong
    vibration gives.
    """
    X = np.atleast_2d(X)
    value = 0.5 + 1.5 * (np.abs(2 * X - 1) ** 2).mean(-1)
    for centre, height, width in _CORNER_BUMPS:
        value = value + height * np.exp(-((X - centre) ** 2).sum(-1) / width**2)
    return value


def _scale(X: np.ndarray, low: float, high: float) -> np.ndarray:
    return low + np.atleast_2d(X) * (high - low)


def branin(X: np.ndarray) -> np.ndarray:
    """Negated Branin on x1 in [-5, 10], x2 in [0, 15] (motors 1 and 2; motor 3 unused):
    maximum -0.397887 at three points, e.g. (pi, 2.275) = (0.5428, 0.1517)."""
    X = np.atleast_2d(X)
    x1 = -5.0 + 15.0 * X[:, 0]
    x2 = 15.0 * X[:, 1]
    b, c, t = 5.1 / (4 * np.pi**2), 5.0 / np.pi, 1.0 / (8 * np.pi)
    return -((x2 - b * x1**2 + c * x1 - 6.0) ** 2 + 10.0 * (1 - t) * np.cos(x1) + 10.0)


def ackley3(X: np.ndarray) -> np.ndarray:
    """Negated Ackley on [-2, 3]^3 (the optimum off-centre): maximum 0 at (0.4, 0.4, 0.4)."""
    Z = _scale(X, -2.0, 3.0)
    a = -20.0 * np.exp(-0.2 * np.sqrt((Z**2).mean(-1)))
    return -(a - np.exp(np.cos(2 * np.pi * Z).mean(-1)) + 20.0 + np.e)


def rosenbrock3(X: np.ndarray) -> np.ndarray:
    """Negated Rosenbrock on [-2, 2]^3: maximum 0 at (0.75, 0.75, 0.75)."""
    Z = _scale(X, -2.0, 2.0)
    return -(100.0 * (Z[:, 1:] - Z[:, :-1] ** 2) ** 2 + (1 - Z[:, :-1]) ** 2).sum(-1)


def levy3(X: np.ndarray) -> np.ndarray:
    """Negated Levy on [-10, 10]^3: maximum 0 at (0.55, 0.55, 0.55)."""
    W = 1 + (_scale(X, -10.0, 10.0) - 1) / 4
    head = np.sin(np.pi * W[:, 0]) ** 2
    mid = ((W[:, :-1] - 1) ** 2 * (1 + 10 * np.sin(np.pi * W[:, :-1] + 1) ** 2)).sum(-1)
    tail = (W[:, -1] - 1) ** 2 * (1 + np.sin(2 * np.pi * W[:, -1]) ** 2)
    return -(head + mid + tail)


_FAR = np.array([0.45, 0.55, 0.5])


def far(X: np.ndarray) -> np.ndarray:
    """One smooth optimum far from every corner: maximum 10 at (0.45, 0.55, 0.5), and a slope
    that falls towards the corners (where the corner prior expects speed)."""
    X = np.atleast_2d(X)
    d2 = ((X - _FAR) ** 2).sum(-1)
    return 10.0 * np.exp(-d2 / 0.08) - 2.0 * d2


@dataclass(frozen=True)
class TestFunction:
    name: str
    fn: Callable[[np.ndarray], np.ndarray]
    best_x: tuple[float, float, float]
    best_value: float


def poor_corners(seed: int):
    """One of a family of landscapes where the corner prior is wrong: the optimum (10) lies
    inside the cube, a second bump (4) elsewhere, and every corner is worth at most 2 (20% of
    the optimum). `seed` draws the bumps' places and widths. f(x) for one gait, noise-free;
    benchmarks add their own noise (10% of the range: sd 1)."""
    r = np.random.default_rng(1000 + seed)
    c1, w1 = r.uniform(0.3, 0.7, 3), r.uniform(0.15, 0.22)
    c2, w2 = r.uniform(0.2, 0.8, 3), r.uniform(0.1, 0.2)

    def f(x) -> float:
        x = np.asarray(x, dtype=float)
        return float(
            10.0 * np.exp(-((x - c1) ** 2).sum() / (2 * w1 * w1))
            + 4.0 * np.exp(-((x - c2) ** 2).sum() / (2 * w2 * w2))
        )

    return f


def _bump(x, centre, height, width) -> float:
    return float(height * np.exp(-((x - centre) ** 2).sum() / (2 * width * width)))


def damaged_corners(seed: int):
    """A family like the damaged robot: the intact robot's best corner (0, 1, 0) is poor (3
    at most), and the best gait (10.5) lies on an edge 0.3-0.4 from a corner that is worth
    about 7 (the tail of its bump): a model that trusts the corners keeps measuring that
    corner.
    `seed` draws the corner, the edge and the distance. f(x), noise-free."""
    r = np.random.default_rng(2000 + seed)
    # a corner two or three edges from the intact best: its bump leaves that corner poor
    intact = (0.0, 1.0, 0.0)
    corners = [
        c
        for c in itertools.product((0.0, 1.0), repeat=3)
        if sum(a != b for a, b in zip(c, intact, strict=True)) >= 2
    ]
    c = np.array(corners[int(r.integers(len(corners)))])
    axis = int(r.integers(3))
    d = float(r.uniform(0.3, 0.4))
    optimum = c.copy()
    optimum[axis] = abs(c[axis] - d)
    width = d / math.sqrt(2 * math.log(10.5 / 7.0))  # the corner at 7

    def f(x) -> float:
        x = np.asarray(x, dtype=float)
        return 0.5 + _bump(x, optimum, 10.5, width) + _bump(x, np.array([0.0, 1, 0]), 0.5, 0.2)

    return f


def one_right_corner(seed: int):
    """A family where the corner prior is half right: one corner (drawn by `seed`) is the
    best gait (10), every other corner is poor (at most 2), and a lower bump (4) lies
    inside. f(x), noise-free."""
    r = np.random.default_rng(3000 + seed)
    c = np.array(list(itertools.product((0.0, 1.0), repeat=3))[int(r.integers(8))])
    inner, w = r.uniform(0.3, 0.7, 3), float(r.uniform(0.12, 0.2))

    def f(x) -> float:
        x = np.asarray(x, dtype=float)
        return 0.5 + _bump(x, c, 9.5, 0.25) + _bump(x, inner, 4.0, w)

    return f


def narrow_peak(seed: int):
    """A plateau (about 1, a gentle slope) with one narrow peak (10, width 0.06) at a place
    `seed` draws: the one reading on the peak looks like a glitch until it is re-run."""
    r = np.random.default_rng(4000 + seed)
    c = r.uniform(0.2, 0.8, 3)
    slope = r.uniform(-0.3, 0.3, 3)

    def f(x) -> float:
        x = np.asarray(x, dtype=float)
        return 1.0 + float(slope @ (x - 0.5)) + _bump(x, c, 9.0, 0.06)

    return f


FAMILIES = {
    "poor-corners": poor_corners,
    "damaged-corners": damaged_corners,
    "one-right-corner": one_right_corner,
    "narrow-peak": narrow_peak,
}


FUNCTIONS: dict[str, TestFunction] = {
    "hartmann3": TestFunction("hartmann3", hartmann3, (0.114614, 0.555649, 0.852547), 3.86278),
    "corners": TestFunction("corners", corners, (0.04525971, 1.0, 0.04525971), 13.8185294),
    "branin": TestFunction("branin", branin, (0.5427730, 0.1516667, 0.5), -0.397887),
    "ackley3": TestFunction("ackley3", ackley3, (0.4, 0.4, 0.4), 0.0),
    "rosenbrock3": TestFunction("rosenbrock3", rosenbrock3, (0.75, 0.75, 0.75), 0.0),
    "levy3": TestFunction("levy3", levy3, (0.55, 0.55, 0.55), 0.0),
    "far": TestFunction("far", far, (0.45, 0.55, 0.5), 10.0),
}


def get_function(name: str) -> TestFunction:
    try:
        return FUNCTIONS[name]
    except KeyError:
        allowed = ", ".join(FUNCTIONS)
        raise ValueError(f"unknown test function {name!r}; allowed: {allowed}") from None
