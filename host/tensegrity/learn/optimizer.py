"""Ask/tell optimisers: `ask()` gives the next gait, `tell(x, y)` records what it did.

A physical trial can fail, be retried, be entered by hand or be resumed next day, so nothing here
runs trials: the caller does. Every suggestion is a pure function of the seed and of the data told
so far (the random generator of suggestion n is derived from (seed, n)), so an optimiser rebuilt
from a journal suggests exactly what the uninterrupted one would have.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.linalg import cho_solve, cholesky

from .acquisition import UCB, Maximiser, make_maximiser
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


class Optimizer(Protocol):
    dim: int

    def ask(self) -> np.ndarray: ...

    def tell(self, x: np.ndarray | list[float], y: float | None, judged: bool = False) -> None: ...

    @property
    def n_observations(self) -> int: ...

    def best(self) -> tuple[np.ndarray, float] | None: ...


class _AskTell:
    """What every optimiser shares: input checks, the data, the seeded generators."""

    def __init__(self, seed: int, dim: int = 3) -> None:
        if not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim!r}")
        self.seed = int(seed)
        self.dim = dim
        self._X: list[np.ndarray] = []
        self._y: list[float] = []
        self.n_discarded = 0
        self._pending: tuple[int, np.ndarray] | None = None
        #: values held back as far above every other (see far_above), each with its gait and
        #: its re-measurement (None until there is one)
        self.suspects: list[Suspect] = []
        self._held: tuple[np.ndarray, float] | None = None

    @property
    def n_observations(self) -> int:
        return len(self._y)

    @property
    def X(self) -> np.ndarray:
        return np.array(self._X).reshape(-1, self.dim)

    @property
    def y(self) -> np.ndarray:
        return np.array(self._y, dtype=float)

    def best(self) -> tuple[np.ndarray, float] | None:
        if not self._y:
            return None
        i = int(np.argmax(self._y))
        return self._X[i].copy(), self._y[i]

    def _rng(self, n: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(n,)))

    def check_x(self, x: np.ndarray | list[float]) -> np.ndarray:
        arr = np.asarray(x, dtype=float)
        if arr.shape != (self.dim,):
            raise ValueError(f"x must have shape ({self.dim},), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"x must be finite, got {arr.tolist()}")
        if np.any(arr < 0.0) or np.any(arr > 1.0):
            raise ValueError(f"x must lie in [0, 1]^{self.dim}, got {arr.tolist()}")
        return arr.copy()

    def ask(self) -> np.ndarray:
        if self._held is not None:
            return self._held[0].copy()  # a value held back is re-measured first
        n = len(self._y)
        if self._pending is None or self._pending[0] != n:
            self._pending = (n, self._suggest(n, self._rng(n)))
        return self._pending[1].copy()

    def tell(self, x: np.ndarray | list[float], y: float | None, judged: bool = False) -> None:
        """Record y at x; y None records a discarded trial (retried, failed): not data.

        A value far above every other (far_above: a tracker that jumped, a unit mistake) is
        held back, not data, and the same gait is suggested again. Its re-measurement
        decides, and a held value itself is never data (so the data are exactly the
        journal's kept trials): a re-measurement that is not far above the data is data (the
        held value was a glitch); one that agrees with it (their excesses over the best
        within a factor AGREE of each other: a true narrow peak, confirmed) is data; one far
        above and disagreeing is not, and the lower of the two is held, to be measured
        again. `suspects` keeps every value held and what became of it; `will_hold` says
        beforehand. `judged=True` takes y as data as it is (data already judged: an
        optimiser rebuilt from another's X and y)."""
        arr = self.check_x(x)
        if y is None:
            self.n_discarded += 1
            return
        y = self._check_y(y)
        if judged:
            self._held = None
            self._take(arr, y)
            return
        held = self._held_at(arr)
        if held is None:
            if self.far_above(y):
                self.suspects.append(Suspect(arr, y))
                self._held = (arr, y)
            else:
                self._take(arr, y)
            return
        self._held = None
        i = len(self.suspects) - 1
        h = held
        if not self.far_above(y):
            self.suspects[i] = Suspect(arr, h, y, False)
            self._take(arr, y)
        elif self._agree(h, y):
            self.suspects[i] = Suspect(arr, h, y, True)
            self._take(arr, y)
        else:
            self.suspects[i] = Suspect(arr, h, y, False)
            low = min(h, y)
            self.suspects.append(Suspect(arr, low))
            self._held = (arr, low)

    def will_hold(self, x: np.ndarray | list[float], y: float) -> bool:
        """Whether tell(x, y) would leave y out of the data (held back, or it disagrees with
        the value held at x: see tell)."""
        arr, y = self.check_x(x), self._check_y(y)
        held = self._held_at(arr)
        if not self.far_above(y):
            return False
        return held is None or not self._agree(held, y)

    def far_above(self, y: float) -> bool:
        """Whether y lies more than FAR_ABOVE times the data's spread (their best minus their
        median, once there are MIN_JUDGED of them) above their best. A landscape's true
        narrow peak costs one re-measurement; a glitch never reaches the model."""
        if len(self._y) < MIN_JUDGED:
            return False
        top, median = max(self._y), float(np.median(self._y))
        return float(y) > top + FAR_ABOVE * (top - median)

    def _agree(self, a: float, b: float) -> bool:
        top = max(self._y)
        lo, hi = sorted((a - top, b - top))
        return lo * AGREE >= hi

    def _held_at(self, arr: np.ndarray) -> float | None:
        """The value held back at this gait, if the one held is at it; a value held at
        another gait (a caller that did not re-measure) is dropped unconfirmed."""
        if self._held is None:
            return None
        x, value = self._held
        if np.array_equal(x, arr):
            return value
        self._held = None
        return None

    def _check_y(self, y) -> float:
        if isinstance(y, bool) or not isinstance(y, int | float | np.floating | np.integer):
            raise ValueError(f"y must be a real number or None, got {y!r}")
        if not math.isfinite(float(y)):
            raise ValueError(f"y must be finite, got {y!r}")
        return float(y)

    def _take(self, arr: np.ndarray, y: float) -> None:
        self._X.append(arr)
        self._y.append(y)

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

    def _suggest(self, n: int, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError


class RandomSearch(_AskTell):
    """Uniform random gaits in [0, 1]^dim."""

    name = "random"

    def _suggest(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(size=self.dim)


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


@dataclass(frozen=True)
class Suspect:
    """A value held back as far above every other, and what its re-measurement gave."""

    x: np.ndarray
    value: float
    #: the re-measurement at x (data), None until there is one
    remeasured: float | None = None
    #: whether the re-measurement agreed with it (a true peak, confirmed) or not (a glitch);
    #: None before it
    confirmed: bool | None = None


#: a value more than this many spreads (best minus median) above the best so far is held
#: back and re-measured (_AskTell.far_above); judged once there are MIN_JUDGED data
FAR_ABOVE = 10.0
MIN_JUDGED = 3
#: a re-measurement agrees with a held value when their excesses over the best are within
#: this factor of each other
AGREE = 4.0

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

#: |y| in model units beyond which the model works on y / 2**k (see data_scale)
SAFE_MAGNITUDE = 1e3


def compress_low_tail(y: np.ndarray) -> np.ndarray:
    """The observations the model sees (profiles with warp_low_tail): those at or above the
    lower quartile as they are, those below it on a log scale, q - s log(1 + (q - y) / s), with
    q the lower quartile and s the interquartile range (or a thousandth of the range where
    that is 0).

    A maximiser needs the model right where the values are high. A stationary GP fitted to
    data with a few very poor values (a corner of a test function 300 below its optimum, a
    gait that stalls the robot) takes its variance and its noise floor from them, and then
    cannot resolve differences near the top: Branin with two such corners among the first ten
    trials ended at a median -0.79 instead of -0.47 (the optimum is -0.398; with the warp,
    -0.40 and -0.42). The map is monotone, continuous with slope 1 at the quartile, and leaves
    the top three quarters untouched, so the ranking of gaits and the model's estimate of the
    good ones keep their meaning; it is a fixed form of the warped GPs of Snelson, Rasmussen
    and Ghahramani (NIPS 2004)."""
    if len(y) < 4:
        return y
    q25, q75 = np.percentile(y, [25.0, 75.0])
    m, s = float(q25), float(q75 - q25)
    if not s > 0:
        s = float(np.max(y) - np.min(y)) * 1e-3
        if not s > 0:
            return y  # every value alike: nothing below the quartile
    out = np.array(y, dtype=float)
    low = out < m
    out[low] = m - s * np.log1p((m - out[low]) / s)
    return out


def unit_scale(y_model: np.ndarray) -> float:
    """What a fitted model divides its data by: their standard deviation (their largest
    magnitude if they are all alike, 1 if they are all 0). It is proportional to the data's
    unit, so the model's data are the same in any unit, to rounding."""
    pre = data_scale(y_model)  # a power of two: huge values do not overflow the variance
    v = np.asarray(y_model, dtype=float) / pre
    sd = float(np.std(v)) if len(v) else 0.0
    if not sd > 0:
        sd = float(np.max(np.abs(v))) if len(v) else 0.0
    return sd * pre if sd > 0 else 1.0


def data_scale(y_model: np.ndarray) -> float:
    """1, or the power of two (exact to divide by) that brings the data's largest magnitude
    within SAFE_MAGNITUDE: finite but huge values (1e200, 1e308) would otherwise overflow the
    kernel's algebra or leave every matrix singular. A robot's speeds (metres per trial) are
    far below it, so every profile computes as before on them."""
    top = float(np.max(np.abs(y_model))) if len(y_model) else 0.0
    if not top <= SAFE_MAGNITUDE:
        return 2.0 ** math.ceil(math.log2(top / SAFE_MAGNITUDE))
    return 1.0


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
