import dataclasses
import math
from pathlib import Path

import pytest
from tensegrity.learn import PROFILES, get_profile


def test_authors_profile_carries_what_their_code_computed():
    p = get_profile("authors-2018")
    assert p.length_scale == pytest.approx(0.15 * math.sqrt(2))
    assert p.length_scale == pytest.approx(0.212, abs=1e-3)
    assert p.noise_var == 0.5 and p.prior_noise_var == 0.05 and p.prior_constant == 0.05
    assert p.kappa == 0.2 and not p.ucb_includes_noise
    assert p.n_init_prior == 0 and p.n_init_no_prior == 10 and p.constant_mean == 0.05
    assert p.maximiser == "cmaes" and not p.fit_hyperparameters


def test_paper_profile_carries_the_printed_numbers():
    p = get_profile("paper")
    assert p.length_scale == 0.15 and p.kappa == 0.2 and p.ucb_includes_noise
    assert p.prior_corner_value == 0.3 and p.prior_centre_value == 0.0


def test_every_profile_is_documented():
    doc = (Path(__file__).parents[2] / "docs" / "learning.md").read_text(encoding="utf-8")
    for name in PROFILES:
        assert f"`{name}`" in doc


@pytest.mark.parametrize(
    "key,value",
    [("kappa", -1.0), ("length_scale", 0.0), ("noise_var", float("nan")), ("n_init_prior", -1)],
)
def test_bad_profile_values_are_refused_with_the_key_named(key, value):
    with pytest.raises(ValueError, match=key):
        dataclasses.replace(get_profile("paper"), **{key: value})


def test_unknown_profile_names_the_allowed_ones():
    with pytest.raises(ValueError, match="paper, authors-2018, modern"):
        get_profile("fast")
