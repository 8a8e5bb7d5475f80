"""What the model sees of the told values: the low tail on a log scale, the data's own unit,
and the values held back as far above every other (a tracker that jumped, a unit mistake).

The optimiser (learn/optimizer.py) tells its data through these: each is a pure function of
the values, so a resumed run sees them alike."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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


def far_above(data: list[float], y: float) -> bool:
    """Whether y lies more than FAR_ABOVE times the data's spread (their best minus their
    median, once there are MIN_JUDGED of them) above their best. A landscape's true narrow
    peak costs one re-measurement; a glitch never reaches the model."""
    if len(data) < MIN_JUDGED:
        return False
    top, median = max(data), float(np.median(data))
    return float(y) > top + FAR_ABOVE * (top - median)


def agree(data: list[float], a: float, b: float) -> bool:
    """Whether two values far above the data agree: their excesses over the data's best
    within a factor AGREE of each other."""
    top = max(data)
    lo, hi = sorted((a - top, b - top))
    return lo * AGREE >= hi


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
