"""Ask/tell optimisers: `ask()` gives the next gait, `tell(x, y)` records what it did.

A physical trial can fail, be retried, be entered by hand or be resumed next day, so nothing here
runs trials: the caller does. Every suggestion is a pure function of the seed and of the data told
so far (the random generator of suggestion n is derived from (seed, n)), so an optimiser rebuilt
from a journal suggests exactly what the uninterrupted one would have.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve, cholesky

from .acquisition import UCB, Maximiser, make_maximiser
from .asktell import Optimizer, RandomSearch, _AskTell
from .fit import (
    MIN_FIT,
    fit_hyperparameters,
    refit_point,
)
from .gp import KERNELS, GaussianProcess, MeanFunction, SquaredExponential
from .means import (
    ConstantMean,
    WeightedMean,
    corner_points,
    corner_prior,
    fit_weights,
    reference_weight,
)
from .profiles import ALGORITHMS, Profile
from .values import Suspect, compress_low_tail, data_scale, unit_scale

__all__ = [
    "ALGORITHMS",
    "BayesOpt",
    "Optimizer",
    "RandomSearch",
    "Recommendation",
    "Suspect",
    "make_optimizer",
    "recommend",
]


class BayesOpt(_AskTell):
    """GP-UCB Bayesian optimisation with a constant mean or the corner prior."""

    def __init__(
        self,
        profile: Profile,
        *,
        prior: bool,
        seed: int,
        maximiser: Maximiser | str | None = None,
        dim: int = 3,
        prior_mean: MeanFunction | None = None,
    ) -> None:
        """`prior_mean`: a prior other than the corners (a simulated robot's map, an earlier
        run's model), in model units; its weight and offset are always fitted to the data."""
        super().__init__(seed, dim)
        if prior and dim != 3 and prior_mean is None:
            raise ValueError("the corner prior is defined for 3 motors only")
        if prior_mean is not None and not prior:
            raise ValueError("a prior mean needs prior=True (the bo-prior algorithm)")
        self.profile = profile
        self.prior = prior
        self.name = "bo-prior" if prior else "bo"
        #: model fits whose every start failed (the profile's fixed values were used instead)
        self.failed_fits = 0
        #: the last fitted prior weight and offset (None: not fitted)
        self.prior_weights: tuple[float, float] | None = None
        #: what model()'s values are multiplied by to be in model units (data_scale)
        self.model_scale = 1.0
        self._use_prior = prior
        self._fits: dict[tuple[int, float, bool], object] = {}
        if maximiser is None:
            maximiser = profile.maximiser
        self.maximiser = make_maximiser(maximiser) if isinstance(maximiser, str) else maximiser
        self.n_init = profile.n_init_prior if prior else profile.n_init_no_prior
        self._prior_mean: MeanFunction | None = prior_mean
        self._corner_prior = prior and prior_mean is None
        self._fit_weights = prior_mean is not None or profile.fit_prior_weight
        if prior and prior_mean is None:
            prior_kernel = SquaredExponential(profile.length_scale, 1.0)
            self._prior_mean = corner_prior(
                prior_kernel,
                profile.prior_corner_value,
                profile.prior_centre_value,
                profile.prior_noise_var,
                profile.prior_constant,
                profile.jitter,
            )

    def _claims(self) -> np.ndarray:
        """The gaits the prior expects most of: the corner prior's 8 corners, or a map's (or
        an earlier run's) best gaits, N_CLAIMS at most, CLAIM_SEPARATION apart."""
        if self._corner_prior:
            return corner_points(self.dim)
        points = getattr(self._prior_mean, "points", None)
        values = getattr(self._prior_mean, "values", None)
        if points is None or values is None:
            return np.zeros((0, self.dim))
        taken: list[np.ndarray] = []
        for i in np.argsort(-np.asarray(values), kind="stable"):
            p = np.asarray(points[i], dtype=float)
            if all(np.abs(p - q).max() >= CLAIM_SEPARATION for q in taken):
                taken.append(p)
            if len(taken) == N_CLAIMS:
                break
        return np.array(taken).reshape(-1, self.dim)

    def prior_credible(self) -> bool:
        """Whether the data still support the prior (profiles that try its claims first): once
        CREDIBLE_AFTER of its claims have been tried, they must do at least as well, on
        average, as the median of the random trials (the first n_init_no_prior observations
        that are not claims: a fair sample of the landscape, where the gaits BO picks later
        are not). A prior the data contradict is dropped: the model, the initial random
        trials and the claims are then those of BO without prior. A pure function of the data
        told, in order (a resumed run decides alike)."""
        if self._prior_mean is None:
            return False
        if not self.profile.corners_first or not self._y:
            return True
        X, y = self.X, self.y
        at = np.zeros(len(y), dtype=bool)
        for c in self._claims():
            at |= np.all(np.abs(X - c) < 1e-9, axis=1)
        sample = ~at
        sample[self.profile.n_init_no_prior :] = False
        if at.sum() < CREDIBLE_AFTER or not sample.any():
            return True
        return float(np.mean(y[at])) >= float(np.median(y[sample]))

    def mean_function(self, y_model: np.ndarray | None = None) -> MeanFunction:
        if self._prior_mean is not None and self._use_prior:
            return self._prior_mean
        if self.profile.constant_mean is None:
            value = float(np.mean(y_model)) if y_model is not None and len(y_model) else 0.0
            return ConstantMean(value)
        return ConstantMean(self.profile.constant_mean)

    def model(self) -> GaussianProcess:
        """The GP fitted to the data told so far, in model units divided by `model_scale`
        (1 unless the values are beyond SAFE_MAGNITUDE: see data_scale)."""
        p = self.profile
        X = self.X
        raw = self.y * p.y_scale
        y = compress_low_tail(raw) if p.warp_low_tail else raw
        # fitted profiles work on the data divided by their own spread (that of the data the
        # kernel was fitted on: constant between refits), so that no floor, jitter or
        # tolerance below is absolute: the same landscape in any unit gives the same gaits.
        # The fixed profiles' numbers are in metres per trial (the paper's), as they are.
        unitless = p.fit_hyperparameters and len(y) >= 1
        if unitless:
            s = refit_point(len(y)) if len(y) >= MIN_FIT else len(y)
            scale = unit_scale(compress_low_tail(raw[:s]) if p.warp_low_tail else raw[:s])
        else:
            scale = data_scale(y)
        self.model_scale = scale
        if scale != 1.0:
            y = y / scale
        self._use_prior = self.prior_credible()
        if self._prior_mean is not None and not self._use_prior:
            self.prior_weights = (0.0, 0.0)  # dropped: the data contradict it
        mean = self.mean_function(y)
        prior = self._prior_mean is not None and self._use_prior
        if scale != 1.0 and prior:
            mean = WeightedMean(mean, 1.0 / scale)  # the prior in the data's units
        kernel = KERNELS[p.kernel](p.length_scale, p.signal_var)
        noise = p.noise_var
        if unitless:
            # before a fit: the profile's variance taken as the data's spread, its noise in
            # the same proportion
            kernel = KERNELS[p.kernel](p.length_scale, 1.0)
            noise = p.noise_var / p.signal_var
        weighted = self._fit_weights and prior and len(y) >= 2
        if p.fit_hyperparameters and len(y) >= MIN_FIT:
            s = refit_point(len(y))
            key = (s, scale, prior)
            if key not in self._fits:
                # a pure function of the first s observations: a resumed run fits the same
                # (the warp too is that of the first s)
                ys = (compress_low_tail(raw[:s]) if p.warp_low_tail else raw[:s]) / scale
                m = self.mean_function(ys)
                if scale != 1.0 and prior:
                    m = WeightedMean(m, 1.0 / scale)
                self._fits = {key: fit_hyperparameters(X[:s], ys, m, p.jitter, weighted, p.kernel)}
            fitted = self._fits[key]
            if fitted is None:
                self.failed_fits += 1
            else:
                kernel, noise, weights = fitted
                if weights is not None and s == len(y):
                    mean = WeightedMean(mean, *weights)
                    self._set_prior_weights(weights, y, mean.base(X), unitless)
                    return GaussianProcess(kernel, mean, noise, p.jitter).fit(X, y)
                if weights is None:
                    return GaussianProcess(kernel, mean, noise, p.jitter).fit(X, y)
        if weighted:
            # fixed hyperparameters: only the prior's weight and offset are fitted
            K = kernel(X, X)
            K[np.diag_indices_from(K)] += noise + p.jitter
            L = cholesky(K, lower=True, check_finite=False)
            base = mean(X)
            weights = fit_weights(
                lambda B: cho_solve((L, True), B, check_finite=False), y, base, unitless
            )
            mean = WeightedMean(mean, *weights)
            self._set_prior_weights(weights, y, base, unitless)
            return GaussianProcess(kernel, mean, noise, p.jitter).fit(X, y, L)
        return GaussianProcess(kernel, mean, noise, p.jitter).fit(X, y)

    def _set_prior_weights(self, weights, y, base, relative: bool) -> None:
        """prior_weights: the fitted weight (for fitted profiles, against the weight that
        gives the prior the data's spread: the same in any unit) and offset."""
        w = reference_weight(y, base) if relative else 1.0
        self.prior_weights = (weights[0] / w, weights[1])

    def acquisition(self, gp: GaussianProcess | None = None) -> UCB:
        gp = self.model() if gp is None else gp
        return UCB(gp, self.profile.kappa, self.profile.ucb_includes_noise)

    def _suggest(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if n < self.n_init:
            return rng.uniform(size=self.dim)
        credible = self.prior_credible()
        if self.profile.corners_first and self.prior and not credible:
            # the data contradict the prior: BO without it, its random start included
            if n < self.profile.n_init_no_prior:
                return rng.uniform(size=self.dim)
        acquisition = None
        if self.profile.corners_first and self.prior and credible:
            # where the prior expects speed, each such gait once, before its weight is trusted:
            # a weight fitted away from the prior's peaks could discount them unseen, and a
            # map of another robot is most wrong exactly there; only while the data agree,
            # and, once there are as many other gaits as BO without prior starts from, only
            # while the weight fitted to them keeps the prior
            tried = self.X
            untried = [c for c in self._claims() if not np.any(np.all(np.abs(tried - c) < 1e-9, 1))]
            if untried:
                others = len(self._y) - (len(self._claims()) - len(untried))
                if others < self.profile.n_init_no_prior:
                    return untried[0]
                acquisition = self.acquisition()
                if self.prior_weights is None or self.prior_weights[0] >= CLAIM_WEIGHT:
                    return untried[0]
        top = self.X[np.argsort(-self.y, kind="stable")[:4]]
        acquisition = self.acquisition() if acquisition is None else acquisition
        x = self.maximiser.maximise(acquisition, self.dim, rng, near=top)
        if self.profile.fit_hyperparameters and _REPEAT_RULE:
            x = self._new_unless_repeat_pays(acquisition, x, rng)
        return x

    def _new_unless_repeat_pays(self, acquisition: UCB, x: np.ndarray, rng) -> np.ndarray:
        """x, unless it is a gait already tried and some untried gait is worth as much to the
        model: a re-measurement must be worth more than anything new. (A flat or degenerate
        model, every value equal, otherwise offers the same gaits again and again.)"""
        X = self.X
        same = np.abs(X - x).max(axis=1) < REPEAT_DISTANCE
        if not np.any(same):
            return x
        gp = acquisition.gp
        # 30 trials are the budget: a gait measured REPEAT_LIMIT times is measured again only
        # where its measurements are noisier than the model believes (repeat_justified)
        capped = same.sum() >= REPEAT_LIMIT and not repeat_justified(gp, same)
        # a model whose signal is no larger than its noise has found no structure: nothing
        # says a re-measurement is worth more, so something new is tried; nor is one worth
        # anything where the measurements are all but exact (a test function, noise fitted at
        # its floor): the value is known, and repeating it teaches nothing
        structure = gp.kernel.variance > 10.0 * (gp.noise_var + gp.jitter)
        noisy = gp.noise_var > REPEAT_NOISE * gp.kernel.variance
        from scipy.stats import qmc

        candidates = qmc.Sobol(self.dim, scramble=True, seed=rng).random(REPEAT_CANDIDATES)
        near = np.abs(candidates[:, None, :] - X[None, :, :]).max(axis=2).min(axis=1)
        candidates = candidates[near >= REPEAT_DISTANCE]
        if not len(candidates):
            return x
        values = acquisition.value(candidates)
        i = int(np.argmax(values))
        if (
            capped
            or not structure
            or not noisy
            or values[i] >= float(acquisition.value(x[None])[0])
        ):
            return candidates[i]
        return x


def repeat_justified(gp: GaussianProcess, same: np.ndarray) -> bool:
    """Whether one more measurement of the gait measured at `same` (a mask over gp's data)
    is worth a trial: its measurements disagree by more than the model's noise says they
    should (their sample sd above REPEAT_SPREAD times the fitted noise's sd: noise that grows
    with speed, a gait that sometimes tumbles), so the model's estimate there is less sure
    than it believes and only measuring it again settles it. Otherwise REPEAT_LIMIT
    measurements have said what they can. In model units."""
    ys = gp.y[same]
    if len(ys) < 2:
        return False
    return float(np.std(ys, ddof=1)) > REPEAT_SPREAD * math.sqrt(gp.noise_var + gp.jitter)


#: claims tried before the data may discredit the prior (BayesOpt.prior_credible)
CREDIBLE_AFTER = 2
#: the fitted prior weight below which untried claims are no longer offered
CLAIM_WEIGHT = 0.5
#: a suggestion this close (max-norm) to a tried gait is a repeat; untried candidates screened
REPEAT_DISTANCE = 1e-3
REPEAT_CANDIDATES = 512
#: measurements of one gait after which another needs repeat_justified; and how much more
#: than the fitted noise they must disagree for that
REPEAT_LIMIT = 3
REPEAT_SPREAD = 2.0
#: noise variance over the kernel's below which measurements count as exact (1% in sd)
REPEAT_NOISE = 1e-4
_REPEAT_RULE = True

#: a data prior's claims: its best gaits, at most this many, each this far from the others
N_CLAIMS = 8
CLAIM_SEPARATION = 0.3


def make_optimizer(
    algorithm: str,
    profile: Profile,
    seed: int,
    maximiser: Maximiser | str | None = None,
    dim: int = 3,
    prior_mean: MeanFunction | None = None,
) -> RandomSearch | BayesOpt:
    if algorithm == "random":
        return RandomSearch(seed, dim)
    if algorithm in ("bo-prior", "bo"):
        return BayesOpt(
            profile,
            prior=algorithm == "bo-prior",
            seed=seed,
            maximiser=maximiser,
            dim=dim,
            prior_mean=prior_mean,
        )
    raise ValueError(f"unknown algorithm {algorithm!r}; allowed: {', '.join(ALGORITHMS)}")


@dataclass(frozen=True)
class Recommendation:
    """The gait the model believes best among those tried, and its estimate there.

    The best single trial is the maximum of noisy samples and flatters every method; the
    posterior mean at the recommended gait is the model's own, less lucky, estimate.
    """

    x: np.ndarray
    #: the GP posterior mean at x, in the told unit (cm/s)
    estimate: float
    #: the told value of the trial at x (the best of them, if x was tried more than once)
    observed: float


def recommend(optimizer: RandomSearch | BayesOpt, profile: Profile) -> Recommendation | None:
    """The observed gait with the highest posterior mean, and that mean.

    A BO run's own model is used; random search has none, so a GP with the profile's settings
    and no prior is fitted to its data (the same estimator, so methods can be compared).
    """
    if optimizer.n_observations == 0:
        return None
    model_of = optimizer
    if not isinstance(optimizer, BayesOpt):
        model_of = BayesOpt(profile, prior=False, seed=0, dim=optimizer.dim)
        for x, y in zip(optimizer.X, optimizer.y, strict=True):
            model_of.tell(x, float(y), judged=True)
    X, y = model_of.X, model_of.y
    mu, _ = model_of.model().predict(X)
    i = int(np.argmax(mu))
    same = np.all(X == X[i], axis=1)
    estimate = float(mu[i]) * model_of.model_scale / profile.y_scale
    return Recommendation(X[i].copy(), estimate, float(y[same].max()))
