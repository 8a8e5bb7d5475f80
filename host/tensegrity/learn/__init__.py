"""The learning engine: Gaussian process, mean functions, acquisition, optimisers (ask/tell)."""

from __future__ import annotations

from .optimizer import ALGORITHMS, BayesOpt, Optimizer, RandomSearch, make_optimizer
from .profiles import PROFILES, Profile, get_profile

__all__ = [
    "ALGORITHMS",
    "BayesOpt",
    "Optimizer",
    "PROFILES",
    "Profile",
    "RandomSearch",
    "get_profile",
    "make_optimizer",
]
