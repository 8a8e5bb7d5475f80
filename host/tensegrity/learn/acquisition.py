"""The acquisition function (UCB) and the maximisers that find its optimum over [0, 1]^d."""

from __future__ import annotations

import functools
from typing import Protocol

import numpy as np
from scipy.optimize import minimize

from .gp import GaussianProcess
from .profiles import MAXIMISER_NAMES

_TINY_VAR = 1e-12
#: observations up to which the full Sobol screen is used, and the smallest screen
SCREEN_FULL_N = 256
SCREEN_MIN = 256


class Objective(Protocol):
    """A function to maximise over rows of X in [0, 1]^d."""

    def value(self, X: np.ndarray) -> np.ndarray: ...

    def value_and_grad(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class UCB:
    """Upper confidence bound mu(x) + kappa * sigma(x) of a fitted GP.

    With `include_noise` the variance includes the GP's observation noise, as the paper's printed
    sigma_t^2 does; without it, it is the latent variance (what limbo's UCB computed).
    """

    def __init__(self, gp: GaussianProcess, kappa: float, include_noise: bool) -> None:
        if not np.isfinite(kappa) or kappa < 0:
            raise ValueError(f"kappa must be >= 0, got {kappa!r}")
        self.gp = gp
        self.kappa = float(kappa)
        self._extra = gp.noise_var if include_noise else 0.0

    def value(self, X: np.ndarray) -> np.ndarray:
        mu, var = self.gp.predict(X)
        return mu + self.kappa * np.sqrt(var + self._extra)

    def value_and_grad(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mu, var, dmu, dvar = self.gp.predict_with_grad(X)
        sd = np.sqrt(var + self._extra + _TINY_VAR)
        return mu + self.kappa * np.sqrt(var + self._extra), dmu + self.kappa * dvar / (2 * sd)[
            :, None
        ]


class Maximiser(Protocol):
    name: str

    def maximise(
        self,
        objective: Objective,
        dim: int,
        rng: np.random.Generator,
        near: np.ndarray | None = None,
    ) -> np.ndarray:
        """The x in [0, 1]^dim maximising objective; `near`: points worth searching around."""
        ...


class SobolLbfgsb:
    """Screen a scrambled Sobol set in one batch, then polish the best starts with L-BFGS-B.

    The starts are polished together, as one bounded problem whose objective is the sum of the
    acquisition at each start (the starts do not interact, so this is k independent ascents for
    the price of one optimiser call), using the acquisition's analytic gradient.
    """

    name = "sobol-lbfgsb"

    def __init__(
        self,
        n_screen: int = 1024,
        n_starts: int = 6,
        maxiter: int = 200,
        min_separation: float = 0.05,
        n_near: int = 32,
    ) -> None:
        if n_screen < 1 or n_starts < 1 or n_starts > n_screen:
            raise ValueError(
                f"need 1 <= n_starts <= n_screen, got n_starts={n_starts}, n_screen={n_screen}"
            )
        self.n_screen = n_screen
        self.n_starts = n_starts
        self.maxiter = maxiter
        self.min_separation = min_separation
        self.n_near = n_near

    def maximise(
        self,
        objective: Objective,
        dim: int,
        rng: np.random.Generator,
        near: np.ndarray | None = None,
    ) -> np.ndarray:
        # a Sobol set with a random shift modulo 1 (Cranley-Patterson rotation): randomised
        # like a scrambled one at a tenth of the cost. Screening costs O(n^2) a point for n
        # observations: past SCREEN_FULL_N of them the set halves for each doubling of n
        # (a model of hundreds of trials has narrowed where UCB can peak)
        n_obs = getattr(getattr(objective, "gp", None), "n", 0)
        n_screen = self.n_screen
        while n_obs > SCREEN_FULL_N and n_screen > SCREEN_MIN:
            n_screen //= 2
            n_obs //= 2
        screen = (_sobol(dim, n_screen) + rng.uniform(size=dim)) % 1.0
        # Sobol points avoid the faces, where UCB often peaks (the corners, for the robot)
        parts = [screen, _lattice(dim)]
        if near is not None and len(near):
            # UCB's best pockets sit between good observations, often smaller than the
            # Sobol spacing: screen clouds around them too
            for sd in (0.02, 0.08):
                cloud = near[:, None, :] + rng.normal(0.0, sd, (len(near), self.n_near, dim))
                parts.append(np.clip(cloud.reshape(-1, dim), 0.0, 1.0))
        screen = np.vstack(parts)
        values = objective.value(screen)
        best = _diverse_best(screen, values, self.n_starts, self.min_separation)
        starts = screen[best]
        k = len(starts)
        # UCB has a kink at every observed gait (sigma ~ distance there), where a gradient
        # method stalls; observed gaits are often lattice points. Polish from points nudged off
        # them; the screened points themselves stay candidates.
        nudged = np.clip(starts + rng.uniform(-0.01, 0.01, starts.shape), 0.0, 1.0)

        def negative_sum(z: np.ndarray) -> tuple[float, np.ndarray]:
            v, g = objective.value_and_grad(z.reshape(k, dim))
            return -float(v.sum()), -g.ravel()

        result = minimize(
            negative_sum,
            nudged.ravel(),
            jac=True,
            method="L-BFGS-B",
            bounds=[(0.0, 1.0)] * (k * dim),
            options={"maxiter": self.maxiter, "ftol": 1e-12, "gtol": 1e-9},
        )
        polished = np.clip(result.x.reshape(k, dim), 0.0, 1.0)
        candidates = np.vstack([polished, starts])
        cand_values = np.concatenate([objective.value(polished), values[best]])
        return candidates[int(np.argmax(cand_values))].copy()


def _diverse_best(points: np.ndarray, values: np.ndarray, k: int, min_sep: float) -> np.ndarray:
    """Indices of the best k points, greedily skipping any closer than min_sep to one taken.

    Polishing k starts in one basin finds one maximum k times; spread starts find the others.
    """
    remaining = values.astype(float).copy()
    taken: list[int] = []
    while len(taken) < k and np.isfinite(remaining).any():
        i = int(np.argmax(remaining))
        taken.append(i)
        close = ((points - points[i]) ** 2).sum(1) < min_sep**2
        remaining[close] = -np.inf
    return np.array(taken)


@functools.lru_cache(maxsize=8)
def _sobol(dim: int, n: int) -> np.ndarray:
    from scipy.stats import qmc  # scipy.stats takes 0.7 s to import: only when first needed

    points = qmc.Sobol(d=dim, scramble=False).random(n)
    points.setflags(write=False)
    return points


def _lattice(dim: int) -> np.ndarray:
    """The 3^dim points of {0, 0.5, 1}^dim: corners, edge and face centres, the centre."""
    axes = np.meshgrid(*([np.array([0.0, 0.5, 1.0])] * dim), indexing="ij")
    return np.stack(axes, -1).reshape(-1, dim)


class Cmaes:
    """CMA-ES (pycma), bounded to [0, 1]^d, with IPOP restarts: what the paper used.

    The best point seen over all restarts is returned.
    """

    name = "cmaes"

    def __init__(self, sigma0: float = 0.5, restarts: int = 1, incpopsize: float = 2.0) -> None:
        if not 0 < sigma0 <= 1:
            raise ValueError(f"sigma0 must be in (0, 1], got {sigma0!r}")
        if restarts < 0:
            raise ValueError(f"restarts must be >= 0, got {restarts!r}")
        self.sigma0 = sigma0
        self.restarts = restarts
        self.incpopsize = incpopsize

    def maximise(
        self,
        objective: Objective,
        dim: int,
        rng: np.random.Generator,
        near: np.ndarray | None = None,
    ) -> np.ndarray:
        import cma  # imported here: pycma is slow to import and only this maximiser needs it

        best_x = np.full(dim, 0.5)
        best_v = -np.inf

        def batch(solutions: list[np.ndarray]) -> list[float]:
            nonlocal best_x, best_v
            X = np.clip(np.asarray(solutions, dtype=float), 0.0, 1.0)
            v = objective.value(X)
            i = int(np.argmax(v))
            if v[i] > best_v:
                best_v, best_x = float(v[i]), X[i].copy()
            return list(-v)

        options = {
            "bounds": [0.0, 1.0],
            "seed": int(rng.integers(1, 2**31 - 1)),
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
        }
        x0 = rng.uniform(size=dim)
        cma.fmin(
            None,
            x0,
            self.sigma0,
            options=options,
            restarts=self.restarts,
            incpopsize=self.incpopsize,
            parallel_objective=batch,
        )
        return best_x


MAXIMISERS = {"sobol-lbfgsb": SobolLbfgsb, "cmaes": Cmaes}
if tuple(MAXIMISERS) != MAXIMISER_NAMES:  # pragma: no cover - caught by any import in the tests
    raise ImportError("MAXIMISER_NAMES in profiles.py must list the maximisers of acquisition.py")


def make_maximiser(name: str) -> Maximiser:
    try:
        return MAXIMISERS[name]()
    except KeyError:
        allowed = ", ".join(sorted(MAXIMISERS))
        raise ValueError(f"unknown maximiser {name!r}; allowed: {allowed}") from None
