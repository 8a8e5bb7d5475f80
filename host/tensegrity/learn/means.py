"""Mean functions: what the GP expects before it has seen the robot.

The GP models the difference between the mean and the robot, so a new prior (from a simulator,
from an earlier run) is a new mean and nothing else.
"""

from __future__ import annotations

import itertools

import numpy as np

from .gp import GaussianProcess, SquaredExponential


class ConstantMean:
    """m(x) = value everywhere."""

    def __init__(self, value: float) -> None:
        if not np.isfinite(value):
            raise ValueError(f"constant mean must be finite, got {value!r}")
        self.value = float(value)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return np.full(np.atleast_2d(X).shape[0], self.value)

    def grad(self, X: np.ndarray) -> np.ndarray:
        return np.zeros_like(np.atleast_2d(np.asarray(X, dtype=float)))

    def kernel_expansion(self) -> tuple[np.ndarray, np.ndarray, float, None]:
        return np.zeros((0, 0)), np.zeros(0), self.value, None

    def __repr__(self) -> str:
        return f"ConstantMean({self.value!r})"


class GPMean:
    """The posterior mean of a GP through hand-picked points; its variance is ignored.

    This is how the paper builds its prior ("a Gaussian process defined by 9 hand-picked
    points and whose variance is ignored").
    """

    def __init__(
        self,
        points: np.ndarray,
        values: np.ndarray,
        kernel: SquaredExponential,
        noise_var: float,
        constant: float = 0.0,
        jitter: float = 1e-8,
    ) -> None:
        points = np.asarray(points, dtype=float)
        values = np.asarray(values, dtype=float)
        self.points = points
        self.values = values
        self.kernel = kernel
        self.constant = float(constant)
        gp = GaussianProcess(kernel, ConstantMean(constant), noise_var, jitter).fit(points, values)
        # the posterior mean is a kernel expansion c + k(x, P) w: keep only w
        self._weights = gp.weights

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        return self.constant + self.kernel(X, self.points) @ self._weights

    def grad(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        K = self.kernel(X, self.points)
        return np.einsum("mnd,n->md", self.kernel.grad_a(X, self.points, K), self._weights)

    def kernel_expansion(self) -> tuple[np.ndarray, np.ndarray, float, SquaredExponential]:
        """m(x) = constant + kernel(x, points) @ weights."""
        return self.points, self._weights, self.constant, self.kernel

    def __repr__(self) -> str:
        return f"GPMean({len(self.values)} points)"


def corner_points(dim: int = 3) -> np.ndarray:
    """The 2**dim corners of [0, 1]^dim, in binary order (0,0,0), (0,0,1), ..."""
    return np.array(list(itertools.product((0.0, 1.0), repeat=dim)))


def corner_prior(
    kernel: SquaredExponential,
    corner_value: float,
    centre_value: float,
    noise_var: float,
    constant: float = 0.0,
    jitter: float = 1e-8,
) -> GPMean:
    """The paper's prior: speed expected at the motor-speed corners, none at the centre.

    The paper prints 8 points of which one is repeated; the authors' code uses the 8 corners of
    [0, 1]^3 (value 0.3 each) and the centre (value 0), and so does this.
    """
    corners = corner_points(3)
    points = np.vstack([corners, [[0.5, 0.5, 0.5]]])
    values = np.array([corner_value] * len(corners) + [centre_value])
    return GPMean(points, values, kernel, noise_var, constant, jitter)
