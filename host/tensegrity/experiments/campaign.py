"""Campaigns: many learning runs, each an ordinary run directory, run by any Executor.

A campaign is a small TOML file (`campaigns/paper.toml` ships with the package):

    name = "paper"
    seed = 2018
    replicates = 20
    trials = 30
    remeasure = 5                      # re-runs of each replicate's recommended gait
    [[condition]]
    name = "bo-prior/intact"
    robot = "sim:intact"
    algorithm = "bo-prior"             # bo-prior, bo, random
    profile = "paper"                  # optional
    paper = [11.5, 8.1, 13.7]          # optional: the paper's median, 5th, 95th percentile
    [amplitude]                        # optional: strut-end amplitude of random gaits
    robots = ["sim:intact", "sim:rigid"]
    gaits = 50

Layout of a campaign directory: `campaign.json` (the campaign as run), `runs/CONDITION/repNNN/`
(a run directory each, with its journal and `summary.json`) and `amplitude/ROBOT/chunkNNN.json`.
Seeds come from the campaign seed, the condition's name and the replicate's number, so results
do not depend on the number of workers or the order jobs finish in; a finished job is never run
again, an interrupted one continues from its journal."""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .. import TensegrityError
from ..config import ConfigError, toml_text
from ..learn import ALGORITHMS, PROFILES
from ..robots import parse_robot_spec

CAMPAIGN_FILE = "campaign.json"


SUMMARY_FILE = "summary.json"


FORMAT = "tensegrity-campaign/1"


AMPLITUDE_CHUNK = 10


class CampaignError(TensegrityError):
    """A campaign file or directory cannot be used as asked."""


@dataclass(frozen=True)
class Condition:
    name: str
    robot: str
    algorithm: str = "bo-prior"
    profile: str = "paper"
    maximiser: str | None = None
    #: the paper's (median, 5th, 95th percentile) after 30 trials, in cm/s, where it has one
    paper: tuple[float, float, float] | None = None
    #: bo-prior's prior (corners, sim:VARIANT[@MODEL], a map file), or the name of another
    #: condition of the campaign whose run of the same replicate number becomes the prior
    prior: str | None = None
    prior_from: str | None = None

    @property
    def slug(self) -> str:
        return self.name.replace("/", "_").replace(" ", "_")


@dataclass(frozen=True)
class Campaign:
    name: str
    seed: int
    replicates: int
    trials: int
    conditions: tuple[Condition, ...]
    remeasure: int = 5
    amplitude_robots: tuple[str, ...] = ()
    amplitude_gaits: int = 0
    #: the paper's amplitude figures, robot -> (median, 5th, 95th) in cm
    amplitude_paper: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["conditions"] = [asdict(c) for c in self.conditions]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Campaign:
        conditions = tuple(
            Condition(**{**c, "paper": tuple(c["paper"]) if c.get("paper") else None})
            for c in d["conditions"]
        )
        return cls(
            name=d["name"],
            seed=d["seed"],
            replicates=d["replicates"],
            trials=d["trials"],
            conditions=conditions,
            remeasure=d.get("remeasure", 5),
            amplitude_robots=tuple(d.get("amplitude_robots", ())),
            amplitude_gaits=d.get("amplitude_gaits", 0),
            amplitude_paper={k: tuple(v) for k, v in d.get("amplitude_paper", {}).items()},
        )

    def with_(self, **changes: Any) -> Campaign:
        from dataclasses import replace

        return replace(self, **changes)


def _int(table: dict, key: str, default: int, low: int, where: str) -> int:
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise CampaignError(f"{where}: {key} must be an integer >= {low}, got {v!r}")
    return v


def _triple(v: Any, where: str) -> tuple[float, float, float] | None:
    if v is None:
        return None
    if not (
        isinstance(v, list)
        and len(v) == 3
        and all(isinstance(x, int | float) and math.isfinite(x) for x in v)
    ):
        raise CampaignError(f"{where}: paper must be [median, p5, p95], got {v!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def parse_campaign(data: dict[str, Any], where: str = "campaign") -> Campaign:
    """A Campaign from parsed TOML; CampaignError naming the bad key otherwise."""
    known = {
        "name",
        "seed",
        "replicates",
        "trials",
        "remeasure",
        "condition",
        "amplitude",
    }
    unknown = sorted(set(data) - known)
    if unknown:
        raise CampaignError(f"{where}: unknown key(s) {', '.join(unknown)}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise CampaignError(f"{where}: name must be a non-empty string")
    conditions = []
    raw = data.get("condition")
    if not isinstance(raw, list) or not raw:
        raise CampaignError(f"{where}: at least one [[condition]] is needed")
    for i, c in enumerate(raw):
        w = f"{where}: condition {i + 1}"
        if not isinstance(c, dict):
            raise CampaignError(f"{w} must be a table")
        allowed = {
            "name",
            "robot",
            "algorithm",
            "profile",
            "maximiser",
            "paper",
            "prior",
        }
        allowed |= {"prior_from"}
        bad = sorted(set(c) - allowed)
        if bad:
            raise CampaignError(f"{w}: unknown key(s) {', '.join(bad)}")
        if not isinstance(c.get("name"), str) or not c["name"]:
            raise CampaignError(f"{w}: name must be a non-empty string")
        try:
            parse_robot_spec(c.get("robot", ""))
        except ValueError as e:
            raise CampaignError(f"{w} ({c['name']}): {e}") from None
        if c.get("algorithm", "bo-prior") not in ALGORITHMS:
            raise CampaignError(f"{w}: algorithm must be one of {', '.join(ALGORITHMS)}")
        if c.get("profile", "paper") not in PROFILES:
            raise CampaignError(f"{w}: profile must be one of {', '.join(PROFILES)}")
        conditions.append(
            Condition(
                name=c["name"],
                robot=c["robot"],
                algorithm=c.get("algorithm", "bo-prior"),
                profile=c.get("profile", "paper"),
                maximiser=c.get("maximiser"),
                paper=_triple(c.get("paper"), w),
                prior=c.get("prior"),
                prior_from=c.get("prior_from"),
            )
        )
        last = conditions[-1]
        if (last.prior or last.prior_from) and last.algorithm != "bo-prior":
            raise CampaignError(f"{w} ({last.name}): a prior needs algorithm bo-prior")
        if last.prior and last.prior_from:
            raise CampaignError(f"{w} ({last.name}): give prior or prior_from, not both")
    slugs = [c.slug for c in conditions]
    if len(set(slugs)) != len(slugs):
        raise CampaignError(f"{where}: condition names must differ")
    names = {c.name: c for c in conditions}
    for c in conditions:
        if c.prior_from is not None:
            source = names.get(c.prior_from)
            if source is None or source.prior_from is not None:
                raise CampaignError(
                    f"{where}: condition {c.name!r}: prior_from must name another condition "
                    f"of this campaign without a prior_from, got {c.prior_from!r}"
                )
    amplitude = data.get("amplitude", {})
    if not isinstance(amplitude, dict):
        raise CampaignError(f"{where}: [amplitude] must be a table")
    bad = sorted(set(amplitude) - {"robots", "gaits", "paper"})
    if bad:
        raise CampaignError(f"{where}: [amplitude] unknown key(s) {', '.join(bad)}")
    robots = tuple(amplitude.get("robots", ()))
    for r in robots:
        try:
            kind, _ = parse_robot_spec(r)
        except ValueError as e:
            raise CampaignError(f"{where}: [amplitude] {e}") from None
        if kind != "sim":
            raise CampaignError(f"{where}: [amplitude] needs simulated robots, got {r!r}")
    paper_amp = {}
    for robot, v in (amplitude.get("paper") or {}).items():
        paper_amp[robot] = _triple(v, f"{where}: [amplitude.paper] {robot}")
    return Campaign(
        name=name,
        seed=_int(data, "seed", 0, 0, where),
        replicates=_int(data, "replicates", 20, 1, where),
        trials=_int(data, "trials", 30, 1, where),
        conditions=tuple(conditions),
        remeasure=_int(data, "remeasure", 5, 0, where),
        amplitude_robots=robots,
        amplitude_gaits=_int(amplitude, "gaits", 50 if robots else 0, 0, f"{where}: [amplitude]"),
        amplitude_paper=paper_amp,
    )


def builtin_campaigns() -> list[str]:
    folder = resources.files("tensegrity.experiments") / "campaigns"
    return sorted(e.name[:-5] for e in folder.iterdir() if e.name.endswith(".toml"))


def load_campaign(name_or_path: str | Path) -> Campaign:
    """A built-in campaign by name (`paper`) or a TOML file."""
    text = str(name_or_path)
    if not text.endswith(".toml"):
        if text not in builtin_campaigns():
            raise CampaignError(
                f"no campaign {text!r}: built in are {', '.join(builtin_campaigns())}, or give "
                "a .toml file"
            )
        source = resources.files("tensegrity.experiments") / "campaigns" / f"{text}.toml"
        raw = source.read_text(encoding="utf-8")
    else:
        try:
            raw = toml_text(Path(text).read_bytes(), text)
        except OSError as e:
            raise CampaignError(f"cannot read {text}: {e.strerror or e}") from None
        except ConfigError as e:
            raise CampaignError(str(e)) from None
    try:
        data = tomllib.loads(raw)
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{text} is not valid TOML: {e}") from None
    return parse_campaign(data, text)


def replicate_seed(campaign_seed: int, condition: str, replicate: int) -> int:
    """A run's seed, from the campaign's seed, the condition's name and the replicate only."""
    key = f"{campaign_seed}/{condition}/{replicate}".encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:4], "little") & 0x7FFFFFFF
