"""Built-in test functions, to check the optimiser on its own (all maximised over [0, 1]^3)."""

from __future__ import annotations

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


@dataclass(frozen=True)
class TestFunction:
    name: str
    fn: Callable[[np.ndarray], np.ndarray]
    best_x: tuple[float, float, float]
    best_value: float


FUNCTIONS: dict[str, TestFunction] = {
    "hartmann3": TestFunction("hartmann3", hartmann3, (0.114614, 0.555649, 0.852547), 3.86278),
    "corners": TestFunction("corners", corners, (0.04525971, 1.0, 0.04525971), 13.8185294),
}


def get_function(name: str) -> TestFunction:
    try:
        return FUNCTIONS[name]
    except KeyError:
        allowed = ", ".join(FUNCTIONS)
        raise ValueError(f"unknown test function {name!r}; allowed: {allowed}") from None
