"""The ask/tell contract every optimiser keeps: `ask()` gives the next gait, `tell(x, y)`
records what it did; the data, the seeded generators, and the values held back as far above
every other (learn/values.py). Random search is this and nothing more.

A physical trial can fail, be retried, be entered by hand or be resumed next day, so nothing
here runs trials: the caller does. Suggestion n draws from a generator seeded with (seed, n).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from .values import Suspect, agree, far_above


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
            self._held = None  # one held at another gait (not re-measured): dropped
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
        """values.far_above of the data told so far."""
        return far_above(self._y, y)

    def _agree(self, a: float, b: float) -> bool:
        return agree(self._y, a, b)

    def _held_at(self, arr: np.ndarray) -> float | None:
        """The value held back at this gait, if the one held is at it (tell drops one held
        at another gait, unconfirmed: a caller that did not re-measure)."""
        if self._held is not None and np.array_equal(self._held[0], arr):
            return self._held[1]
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

    def _suggest(self, n: int, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError


class RandomSearch(_AskTell):
    """Uniform random gaits in [0, 1]^dim."""

    name = "random"

    def _suggest(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(size=self.dim)
