"""The model's fit: kernel lengths, variance and noise (and a prior's weight and offset) by
maximum marginal likelihood, and when to refit as the data grow."""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_solve, cholesky
from scipy.optimize import minimize

from .gp import KERNELS, SQRT5, MeanFunction, SquaredExponential
from .means import reference_weight, weight_prior

#: observations before hyperparameters are fitted (fewer: the profile's fixed values)
MIN_FIT = 5


def refit_point(n: int) -> int:
    """The number of observations the kernel used with n of them was fitted on: every one up
    to 10, then each time the data have grown by a seventh (11, 13, 15, 17, 19, 22, 25, 29,
    ...): the hyperparameters settle as data grow, so later refits can be rarer. Between
    refits only the posterior (and a prior's weight and offset) is updated: a suggestion
    costs a refit only at those counts."""
    if n <= 10:
        return n
    s = 10
    while True:
        nxt = max(s + 1, int(s * 8 / 7 + 0.5))
        if nxt > n:
            return s
        s = nxt


#: the smallest signal variance scale, in the units of the data the fit is given (the
#: optimiser gives data divided by their own spread, so this is a millionth of their variance):
#: below it, residuals that are all alike would pin the variance near 0 and stop all
#: exploration
VARIANCE_FLOOR = 1e-6


def fit_hyperparameters(
    X: np.ndarray,
    y: np.ndarray,
    mean: MeanFunction,
    jitter: float,
    fit_mean_weights: bool = False,
    kind: str = "se",
) -> tuple[SquaredExponential, float, tuple[float, float] | None] | None:
    """Kernel lengths (one per input), variance and noise maximising the marginal likelihood;
    with `fit_mean_weights`, the mean's weight and offset too (their MAP for each kernel: the
    marginal likelihood is profiled over them). None if every start failed.

    The signal variance is bounded by the residuals' scale around the mean, their offset
    included (mean of r^2, not var(r): residuals that share an offset have a variance near 0),
    with an absolute floor. Fixed starts keep the fit deterministic.
    """
    d = X.shape[1]
    m = mean(X)
    # with the weights fitted, the residuals' scale is taken around the prior at the weight
    # that gives it the data's spread (weight_prior's mean): the same in any unit
    r = y - (reference_weight(y, m) * m if fit_mean_weights else m)
    v0 = max(float(np.mean(r**2)), float(np.var(y)), VARIANCE_FLOOR)
    lo = np.r_[np.full(d, np.log(0.05)), np.log(v0 * 1e-2), np.log(v0 * 1e-6)]
    hi = np.r_[np.full(d, np.log(2.0)), np.log(v0 * 1e2), np.log(v0)]
    H = np.column_stack([m, np.ones_like(m)]) if fit_mean_weights else None
    prior = weight_prior(y, m, relative=True) if fit_mean_weights else None

    def unpack(theta: np.ndarray) -> tuple[SquaredExponential, float]:
        return KERNELS[kind](np.exp(theta[:d]), float(np.exp(theta[d]))), float(
            np.exp(theta[d + 1])
        )

    diff2 = (X[:, None, :] - X[None, :, :]) ** 2  # (n, n, d)

    def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
        return negative_lml(theta, diff2, y if H is not None else r, jitter, H, prior, kind)[:2]

    best_theta, best_value = None, np.inf
    starts = [
        np.r_[np.full(d, np.log(length)), np.log(v0), np.log(v0 * 1e-2)]
        for length in (0.15, 0.4, 1.0)
    ]
    options = {}
    if len(y) > FULL_FIT_N:
        # each evaluation is O(n^3): the best start only, its iterations bounded (the fit is
        # rare at this size, and the hyperparameters have settled)
        values = [objective(start)[0] for start in starts]
        starts = [starts[int(np.argmin(values))]]
        options = {"maxiter": FIT_MAXITER}
    for start in starts:
        res = minimize(
            objective,
            start,
            jac=True,
            method="L-BFGS-B",
            bounds=list(zip(lo, hi, strict=True)),
            options=options,
        )
        if np.isfinite(res.fun) and res.fun < min(best_value, FAILED):
            best_theta, best_value = res.x, float(res.fun)
    if best_theta is None:
        return None
    kernel, noise = unpack(best_theta)
    weights = None
    if H is not None:
        weights = negative_lml(best_theta, diff2, y, jitter, H, prior, kind)[2]
    return kernel, noise, weights


#: observations above which a fit starts from the best of its starts only, and stops after
#: FIT_MAXITER iterations
FULL_FIT_N = 120
FIT_MAXITER = 25

#: what negative_lml gives where K is not positive definite
FAILED = 1e25


def negative_lml(
    theta: np.ndarray,
    diff2: np.ndarray,
    r: np.ndarray,
    jitter: float,
    H: np.ndarray | None = None,
    weight_prior: tuple[np.ndarray, np.ndarray] | None = None,
    kind: str = "se",
) -> tuple[float, np.ndarray, tuple[float, float] | None]:
    """-log p(r | theta) and its gradient in theta = log(lengths..., variance, noise).

    diff2 holds the squared input differences (n, n, d); the gradient is
    -1/2 tr((alpha alpha^T - K^-1) dK/dtheta) (Rasmussen and Williams 2006, eq. 5.9). With H
    (n, 2: the mean at X and ones), r is y and the residual is y - H beta, beta the MAP of the
    mean's weight and offset for this theta; beta is optimal, so the gradient in theta is the
    one at fixed beta. The third value is that beta.
    """
    n, d = len(r), diff2.shape[2]
    lengths2 = np.exp(2 * theta[:d])
    sf2, noise = float(np.exp(theta[d])), float(np.exp(theta[d + 1]))
    scaled = diff2 / lengths2  # (n, n, d)
    if kind == "matern52":
        s5r = SQRT5 * np.sqrt(scaled.sum(-1))
        e = np.exp(-s5r)
        Kf = sf2 * (1.0 + s5r + s5r * s5r / 3.0) * e
        dK_dl = (5.0 / 3.0) * sf2 * (1.0 + s5r) * e  # times scaled_d: dK / dlog l_d
    else:
        Kf = sf2 * np.exp(-scaled.sum(-1))
        dK_dl = 2.0 * Kf
    K = Kf + (noise + jitter) * np.eye(n)
    try:
        L = cholesky(K, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return FAILED, np.zeros_like(theta), None
    beta = None
    if H is not None:
        assert weight_prior is not None
        b, B = weight_prior
        KiH = cho_solve((L, True), H, check_finite=False)
        A = H.T @ KiH + np.diag(1.0 / B)
        beta_v = np.linalg.solve(A, KiH.T @ r + b / B)
        beta = (float(beta_v[0]), float(beta_v[1]))
        r = r - H @ beta_v
        # the weights' prior belongs to what is minimised, so that beta is its optimum in
        # theta's every direction and the gradient below is that of this value
        penalty = 0.5 * float(((beta_v - b) ** 2 / B).sum())
    else:
        penalty = 0.0
    alpha = cho_solve((L, True), r, check_finite=False)
    value = penalty + 0.5 * r @ alpha + np.log(np.diag(L)).sum() + 0.5 * n * np.log(2 * np.pi)
    W = np.outer(alpha, alpha) - cho_solve((L, True), np.eye(n), check_finite=False)
    grad = np.empty_like(theta)
    grad[:d] = -0.5 * np.einsum("ij,ijk->k", W * dK_dl, scaled)
    grad[d] = -0.5 * np.sum(W * Kf)
    grad[d + 1] = -0.5 * noise * np.trace(W)
    return float(value), grad, beta
