"""Settings profiles: which formulas and numbers the learning engine uses.

- `paper`: the formulas printed in Rieffel & Mouret 2018 (Methods), with the numbers it prints.
- `authors-2018`: what the authors' released code computed (limbo at commit 16731119), which
  differs from the printed formulas in the kernel's factor 1/2, the noise, the UCB's variance and
  the prior's own constant mean.
- `modern`: this project's own design; hyperparameters fitted by marginal likelihood.

All profiles model the robot's speed in the unit the authors' code fed its GP: the distance
covered in a 3-s trial, in metres (`y_scale` = 0.03 m per cm/s). That is the unit in which the
prior's 0.3 at the corners (10 cm/s) and kappa = 0.2 were chosen.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

#: what `tensegrity learn --algorithm` takes
ALGORITHMS = ("bo-prior", "bo", "random")
#: the acquisition maximisers (learn/acquisition.py), by name
MAXIMISER_NAMES = ("sobol-lbfgsb", "cmaes")


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    #: beta of k = variance * exp(-||x1 - x2||^2 / beta^2)
    length_scale: float
    #: kernel variance k(x, x)
    signal_var: float
    #: observation noise variance on robot samples, in model units squared
    noise_var: float
    kappa: float
    #: UCB's sigma includes the observation noise (the paper's printed sigma_t^2) or not
    ucb_includes_noise: bool
    #: mean without prior, in model units; None: the mean of the observations
    constant_mean: float | None
    #: the prior GP: value at the 8 corners, at the centre, its noise and its own constant mean
    prior_corner_value: float
    prior_centre_value: float
    prior_noise_var: float
    prior_constant: float
    #: random initial trials without and with the prior
    n_init_no_prior: int
    n_init_prior: int
    #: model units per told unit (told: speed in cm/s)
    y_scale: float
    #: acquisition maximiser used unless another is asked for
    maximiser: str
    #: fit kernel length (one per motor), variance and noise by marginal likelihood
    fit_hyperparameters: bool = False
    #: fit the prior's weight and offset to the data (a prior that can be wrong)
    fit_prior_weight: bool = False
    #: the GP's kernel: "se" (the paper's squared exponential) or "matern52"
    kernel: str = "se"
    #: with the corner prior, try each corner once after the random initial trials
    corners_first: bool = False
    #: model the observations below their lower quartile on a log scale (compress_low_tail):
    #: a few very poor trials then cannot set the model's scale for the good ones
    warp_low_tail: bool = False
    jitter: float = 1e-8
    notes: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        for key in ("length_scale", "signal_var", "y_scale"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be finite and > 0, got {value!r}")
        for key in ("noise_var", "kappa", "prior_noise_var", "jitter"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{key} must be finite and >= 0, got {value!r}")
        for key in ("n_init_no_prior", "n_init_prior"):
            if getattr(self, key) < 0:
                raise ValueError(f"{key} must be >= 0, got {getattr(self, key)!r}")

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["notes"] = list(self.notes)
        return d


PAPER = Profile(
    name="paper",
    description="the formulas printed in the paper's Methods",
    length_scale=0.15,
    signal_var=1.0,
    noise_var=0.01,
    kappa=0.2,
    ucb_includes_noise=True,
    constant_mean=0.05,
    prior_corner_value=0.3,
    prior_centre_value=0.0,
    prior_noise_var=0.0,
    prior_constant=0.0,
    n_init_no_prior=10,
    n_init_prior=0,
    y_scale=0.03,
    maximiser="sobol-lbfgsb",
    notes=(
        "beta = 0.15 in exp(-d^2 / beta^2), kappa = 0.2, sigma_t^2 with the noise term (printed)",
        "the noise variance is not printed: 0.01 m^2 (about 3 cm/s on speed) is this project's",
        "the prior GP goes exactly through the 9 points (its noise is not printed)",
        "the constant mean without prior is not printed: the authors' 0.05",
        "the paper maximised UCB with CMA-ES: --maximiser cmaes gives that",
    ),
)

AUTHORS_2018 = Profile(
    name="authors-2018",
    description="what the authors' 2018 code (limbo 16731119) computed",
    length_scale=0.15 * math.sqrt(2.0),
    signal_var=1.0,
    noise_var=0.5,
    kappa=0.2,
    ucb_includes_noise=False,
    constant_mean=0.05,
    prior_corner_value=0.3,
    prior_centre_value=0.0,
    prior_noise_var=0.05,
    prior_constant=0.05,
    n_init_no_prior=10,
    n_init_prior=0,
    y_scale=0.03,
    maximiser="cmaes",
    notes=(
        "limbo's kernel::Exp was exp(-d^2 / (2 sigma^2)) with sigma = 0.15: beta = 0.212",
        "noise 0.5 on every sample, 0.05 on the prior's points, prior GP constant mean 0.05",
        "UCB = mu + 0.2 sqrt(latent variance); hyperparameters fixed; CMA-ES with IPOP",
    ),
)

MODERN = Profile(
    name="modern",
    description="this project's: length, variance and noise fitted by marginal likelihood",
    length_scale=0.3,
    signal_var=0.01,
    noise_var=1e-4,
    kappa=1.0,
    ucb_includes_noise=False,
    constant_mean=None,
    prior_corner_value=0.3,
    prior_centre_value=0.0,
    prior_noise_var=0.05,
    prior_constant=0.05,
    n_init_no_prior=10,
    n_init_prior=3,
    y_scale=0.03,
    maximiser="sobol-lbfgsb",
    fit_hyperparameters=True,
    fit_prior_weight=True,
    kernel="matern52",
    corners_first=True,
    warp_low_tail=True,
    notes=(
        "one length per motor, kernel variance and noise fitted by marginal likelihood",
        "the prior's weight and offset fitted with them (a prior that is wrong fades to 0)",
        "kappa = 1 in units of the fitted sigma, so it does not depend on the speed's scale",
        "Matern 5/2 kernel; 3 random trials, then each corner once, when the prior is used",
        "without prior the constant mean is the mean of the observations",
        "values below the lower quartile on a log scale: poor trials do not blur the good",
    ),
)

PROFILES: dict[str, Profile] = {p.name: p for p in (PAPER, AUTHORS_2018, MODERN)}
DEFAULT_PROFILE = "paper"


def get_profile(name: str) -> Profile:
    try:
        return PROFILES[name]
    except KeyError:
        allowed = ", ".join(PROFILES)
        raise ValueError(f"unknown profile {name!r}; allowed: {allowed}") from None
