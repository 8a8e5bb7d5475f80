"""Gaussian-process regression on numpy/scipy: a squared-exponential kernel and a mean function.

The GP models the observations minus the mean (limbo's convention): with r = y - m(X),

    mu(x)    = m(x) + k(x, X) K^-1 r
    var(x)   = k(x, x) - k(x, X) K^-1 k(X, x)          (latent variance, clipped at 0)
    K        = k(X, X) + (noise_var + jitter) I

The jitter keeps K positive definite when the same gait is tried twice.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from scipy.linalg import cho_solve, cholesky, solve_triangular


class MeanFunction(Protocol):
    """A prior mean m(x) with its gradient; X is (m, d)."""

    def __call__(self, X: np.ndarray) -> np.ndarray: ...

    def grad(self, X: np.ndarray) -> np.ndarray: ...


class _Stationary:
    """A kernel's length (a scalar or one per input dimension) and variance, checked, and the
    squared scaled distance sum_d (a_d - b_d)^2 / length_d^2 between rows of A and B."""

    def __init__(self, length: float | np.ndarray, variance: float = 1.0) -> None:
        length_arr = np.atleast_1d(np.asarray(length, dtype=float))
        if np.any(~np.isfinite(length_arr)) or np.any(length_arr <= 0):
            raise ValueError(f"kernel length must be finite and > 0, got {length!r}")
        if not np.isfinite(variance) or variance <= 0:
            raise ValueError(f"kernel variance must be finite and > 0, got {variance!r}")
        self.length = length_arr
        self.variance = float(variance)
        self._inv_l2 = 1.0 / length_arr**2

    def _sq(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        a = A * np.sqrt(self._inv_l2)
        b = B * np.sqrt(self._inv_l2)
        sq = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
        return np.maximum(sq, 0.0, out=sq)


class SquaredExponential(_Stationary):
    """k(a, b) = variance * exp(-sum_d (a_d - b_d)^2 / length_d^2).

    This is the paper's form (equation 4 there, length = beta); note there is no factor 1/2.
    `length` is a scalar (isotropic) or one value per input dimension.
    """

    def __call__(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Kernel matrix between rows of A (m, d) and rows of B (n, d): (m, n)."""
        return self.variance * np.exp(-self._sq(A, B))

    def grad_a(self, A: np.ndarray, B: np.ndarray, K: np.ndarray) -> np.ndarray:
        """d k(a_i, b_j) / d a_i as (m, n, d), given K = self(A, B)."""
        diff = A[:, None, :] - B[None, :, :]
        return -2.0 * diff * self._inv_l2 * K[:, :, None]

    def with_grad(self, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """self(A, B) and grad_a together, sharing the differences (for small A)."""
        scaled = (A[:, None, :] - B[None, :, :]) * self._inv_l2  # (m, n, d)
        diff2 = (A[:, None, :] - B[None, :, :]) * scaled
        K = self.variance * np.exp(-diff2.sum(-1))
        return K, -2.0 * scaled * K[:, :, None]


class Matern52(_Stationary):
    """k(a, b) = variance * (1 + sqrt5 r + 5/3 r^2) exp(-sqrt5 r), r^2 = sum_d (a_d - b_d)^2 /
    length_d^2 (Rasmussen and Williams 2006, eq. 4.17): twice differentiable, rougher than the
    squared exponential, the usual choice where nothing says the landscape is very smooth
    (scikit-optimize's default too)."""

    def _r(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        return np.sqrt(self._sq(A, B))

    def __call__(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        s5r = SQRT5 * self._r(A, B)
        return self.variance * (1.0 + s5r + s5r * s5r / 3.0) * np.exp(-s5r)

    def grad_a(self, A: np.ndarray, B: np.ndarray, K: np.ndarray | None = None) -> np.ndarray:
        """d k(a_i, b_j) / d a_i, (m, n, d): -5/3 variance (1 + sqrt5 r) e^(-sqrt5 r) (a-b)/l^2."""
        diff = A[:, None, :] - B[None, :, :]
        s5r = SQRT5 * np.sqrt(np.maximum((diff * diff * self._inv_l2).sum(-1), 0.0))
        f = -(5.0 / 3.0) * self.variance * (1.0 + s5r) * np.exp(-s5r)
        return f[:, :, None] * diff * self._inv_l2

    def with_grad(self, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        diff = A[:, None, :] - B[None, :, :]
        scaled = diff * self._inv_l2
        s5r = SQRT5 * np.sqrt(np.maximum((diff * scaled).sum(-1), 0.0))
        e = np.exp(-s5r)
        K = self.variance * (1.0 + s5r + s5r * s5r / 3.0) * e
        f = -(5.0 / 3.0) * self.variance * (1.0 + s5r) * e
        return K, f[:, :, None] * scaled


SQRT5 = float(np.sqrt(5.0))
KERNELS = {"se": SquaredExponential, "matern52": Matern52}


class GaussianProcess:
    """GP posterior for fixed hyperparameters; refit from scratch with `fit`."""

    def __init__(
        self,
        kernel: SquaredExponential,
        mean: MeanFunction,
        noise_var: float,
        jitter: float = 1e-8,
    ) -> None:
        if not np.isfinite(noise_var) or noise_var < 0:
            raise ValueError(f"noise_var must be finite and >= 0, got {noise_var!r}")
        if not np.isfinite(jitter) or jitter < 0:
            raise ValueError(f"jitter must be finite and >= 0, got {jitter!r}")
        self.kernel = kernel
        self.mean = mean
        self.noise_var = float(noise_var)
        self.jitter = float(jitter)
        self.X = np.zeros((0, 0))
        self.y = np.zeros(0)
        self._L: np.ndarray | None = None
        self._folded: tuple[np.ndarray, np.ndarray, float] | None = None
        self._Linv = np.zeros((0, 0))
        self._alpha = np.zeros(0)

    @property
    def weights(self) -> np.ndarray:
        """K^-1 (y - m(X)): the posterior mean is m(x) + k(x, X) @ weights."""
        return self._alpha.copy()

    @property
    def n(self) -> int:
        return int(self.y.shape[0])

    def fit(self, X: np.ndarray, y: np.ndarray, L: np.ndarray | None = None) -> GaussianProcess:
        """The posterior given (X, y); `L`: the Cholesky factor of this kernel's K(X, X) plus
        noise and jitter, if the caller has it already."""
        X = np.asarray(X, dtype=float)
        y = np.asarray(y, dtype=float)
        if X.ndim != 2 or y.ndim != 1 or X.shape[0] != y.shape[0]:
            raise ValueError(f"fit needs X (n, d) and y (n,), got {X.shape} and {y.shape}")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
            raise ValueError("fit needs finite X and y")
        self.X, self.y = X, y
        if len(y) == 0:
            self._L, self._alpha = None, np.zeros(0)
            return self
        if L is None:
            K = self.kernel(X, X)
            K[np.diag_indices_from(K)] += self.noise_var + self.jitter
            L = cholesky(K, lower=True, check_finite=False)
        self._L = L
        self._alpha = cho_solve((self._L, True), y - self.mean(X), check_finite=False)
        # L^-1 once per fit: predictions then cost matrix products, not triangular solves
        self._Linv = solve_triangular(self._L, np.eye(len(y)), lower=True, check_finite=False)
        self._fold_mean()
        return self

    def _fold_mean(self) -> None:
        """Fold a mean that is itself a kernel expansion with this kernel into this one.

        Then mu(x) = c + k(x, [X; P]) [alpha; w]: one kernel evaluation instead of two.
        """
        self._folded = None
        expansion = getattr(self.mean, "kernel_expansion", None)
        expanded = None if expansion is None else expansion()
        if expanded is None:
            return
        points, weights, constant, kernel = expanded
        if kernel is not None and not (
            type(kernel) is type(self.kernel)
            and np.array_equal(kernel.length, self.kernel.length)
            and kernel.variance == self.kernel.variance
        ):
            return
        Z = np.vstack([self.X, points]) if len(points) else self.X
        self._folded = (Z, np.concatenate([self._alpha, weights]), constant)

    def predict(self, Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and latent variance (no noise term) at rows of Xs."""
        Xs = np.atleast_2d(np.asarray(Xs, dtype=float))
        var = np.full(Xs.shape[0], self.kernel.variance)
        if self._L is None:
            return self.mean(Xs), var
        if self._folded is not None:
            Z, weights, constant = self._folded
            Kz = self.kernel(Xs, Z)
            mu = constant + Kz @ weights
            Ks = Kz[:, : self.n]
        else:
            Ks = self.kernel(Xs, self.X)
            mu = self.mean(Xs) + Ks @ self._alpha
        v = self._Linv @ Ks.T
        var = var - (v * v).sum(0)
        return mu, np.maximum(var, 0.0)

    def predict_with_grad(
        self, Xs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Mean, latent variance and their gradients (m, d) at rows of Xs."""
        Xs = np.atleast_2d(np.asarray(Xs, dtype=float))
        var = np.full(Xs.shape[0], self.kernel.variance)
        if self._L is None:
            return self.mean(Xs), var, self.mean.grad(Xs), np.zeros_like(Xs)
        n = self.n
        if self._folded is not None:
            Z, weights, constant = self._folded
            Kz, dKz = self.kernel.with_grad(Xs, Z)
            mu = constant + Kz @ weights
            dmu = np.einsum("mnd,n->md", dKz, weights)
            Ks, dK = Kz[:, :n], dKz[:, :n]
        else:
            Ks, dK = self.kernel.with_grad(Xs, self.X)  # (m, n), (m, n, d)
            both = getattr(self.mean, "value_and_grad", None)
            m, dm = both(Xs) if both is not None else (self.mean(Xs), self.mean.grad(Xs))
            mu = m + Ks @ self._alpha
            dmu = dm + np.einsum("mnd,n->md", dK, self._alpha)
        v = self._Linv @ Ks.T  # (n, m)
        w = self._Linv.T @ v  # K^-1 k, (n, m)
        var = var - (v * v).sum(0)
        dvar = -2.0 * np.einsum("mnd,nm->md", dK, w)
        clipped = var <= 0.0
        var = np.where(clipped, 0.0, var)
        dvar[clipped] = 0.0
        return mu, var, dmu, dvar

    def log_marginal_likelihood(self) -> float:
        """log p(y | X) of the residuals y - m(X) under the current hyperparameters."""
        if self._L is None:
            return 0.0
        r = self.y - self.mean(self.X)
        return float(
            -0.5 * r @ self._alpha
            - np.log(np.diag(self._L)).sum()
            - 0.5 * self.n * np.log(2.0 * np.pi)
        )
