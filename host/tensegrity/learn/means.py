"""Mean functions: what the GP expects before it has seen the robot.

The GP models the difference between the mean and the robot, so a new prior (from a simulator,
from an earlier run) is a new mean and nothing else.
"""

from __future__ import annotations

import itertools

import numpy as np

from .gp import GaussianProcess, MeanFunction, SquaredExponential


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

    def value_and_grad(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self(X), self.grad(X)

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

    def value_and_grad(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """self(X) and grad(X) from one pass over the differences (the polish's inner loop)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        K, dK = self.kernel.with_grad(X, self.points)
        return self.constant + K @ self._weights, np.einsum("mnd,n->md", dK, self._weights)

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


class WeightedMean:
    """m(x) = weight * base(x) + offset: a prior whose scale and level the data may correct.

    The weight and offset are fitted (`fit_weights`) so that a prior that is wrong costs
    little: a weight near 0 leaves a GP with a constant mean."""

    def __init__(self, base: MeanFunction, weight: float = 1.0, offset: float = 0.0) -> None:
        if not (np.isfinite(weight) and np.isfinite(offset)):
            raise ValueError(f"weight and offset must be finite, got {weight!r}, {offset!r}")
        self.base = base
        self.weight = float(weight)
        self.offset = float(offset)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return self.weight * self.base(X) + self.offset

    def grad(self, X: np.ndarray) -> np.ndarray:
        return self.weight * self.base.grad(X)

    def value_and_grad(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        both = getattr(self.base, "value_and_grad", None)
        v, g = both(X) if both is not None else (self.base(X), self.base.grad(X))
        return self.weight * v + self.offset, self.weight * g

    def kernel_expansion(self):
        expansion = getattr(self.base, "kernel_expansion", None)
        if expansion is None:
            return None
        points, weights, constant, kernel = expansion()
        return points, self.weight * weights, self.weight * constant + self.offset, kernel

    def __repr__(self) -> str:
        return f"WeightedMean({self.base!r}, weight={self.weight:.3g}, offset={self.offset:.3g})"


#: the prior on (weight, offset) of a WeightedMean: the prior is trusted as it is (weight 1,
#: offset 0) until the data say otherwise; weight sd 1 lets it fall to 0 or double
WEIGHT_PRIOR_SD = 1.0


def reference_weight(y: np.ndarray, base_at_X: np.ndarray) -> float:
    """The weight that gives the prior the data's spread: std(y) / std(base) (their largest
    magnitudes where either has no spread; 1 where either is all 0). A weight measured against
    it means the same in every unit of the data."""
    for spread in (np.std, lambda v: np.max(np.abs(v))):
        sy, sb = float(spread(y)), float(spread(base_at_X))
        if sy > 0 and sb > 0 and np.isfinite(sy / sb):
            # bounded so that its square is finite: a prior 1e150 times off the data is
            # no information either way
            return min(max(sy / sb, 1e-150), 1e150)
    return 1.0


def weight_prior(
    y: np.ndarray, base_at_X: np.ndarray, relative: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Prior mean and variances of (weight, offset) for data y: the offset's scale follows the
    data's (a landscape in other units, another level), never below 1e-3 of the data's. With
    `relative`, the weight's too: the prior's shape is trusted at the data's spread
    (reference_weight), whatever the data's unit; otherwise at the prior's own values."""
    w = reference_weight(y, base_at_X) if relative else 1.0
    top = float(np.max(np.abs(y))) if len(y) else 0.0
    scale = max(
        float(np.sqrt(np.mean((y - w * base_at_X) ** 2))),
        float(np.std(y)),
        1e-3 * top if relative else 1e-3,
    )
    if not scale > 0:
        scale = 1e-3
    return np.array([w, 0.0]), np.array([(WEIGHT_PRIOR_SD * w) ** 2, (2.0 * scale) ** 2])


def fit_weights(
    Kinv_apply, y: np.ndarray, base_at_X: np.ndarray, relative: bool = False
) -> tuple[float, float]:
    """MAP (weight, offset) of y ~ N(weight * base(X) + offset, K), with weight_prior:
    (H^T K^-1 H + B^-1)^-1 (H^T K^-1 y + B^-1 b) (Rasmussen and Williams 2006, 2.7)."""
    H = np.column_stack([base_at_X, np.ones_like(base_at_X)])
    b, B = weight_prior(y, base_at_X, relative)
    KiH = Kinv_apply(H)
    A = H.T @ KiH + np.diag(1.0 / B)
    rhs = KiH.T @ y + b / B
    beta = np.linalg.solve(A, rhs)
    return float(beta[0]), float(beta[1])
