"""The learning engine: Gaussian process, mean functions, acquisition, optimisers (ask/tell).

The names below are imported on first use, so that `tensegrity --help` does not pay for scipy.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from .profiles import ALGORITHMS, MAXIMISER_NAMES, PROFILES, Profile, get_profile

_LAZY = {
    "BayesOpt": "optimizer",
    "Optimizer": "asktell",
    "RandomSearch": "asktell",
    "Recommendation": "optimizer",
    "make_optimizer": "optimizer",
    "recommend": "optimizer",
}

__all__ = [
    "ALGORITHMS",
    "MAXIMISER_NAMES",
    "PROFILES",
    "BayesOpt",
    "Optimizer",
    "Profile",
    "RandomSearch",
    "Recommendation",
    "get_profile",
    "make_optimizer",
    "recommend",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value
