"""The report of a campaign: tables beside the paper's numbers, tests, figures; Markdown + HTML.

Each condition is reported three ways, since the best of 30 noisy trials flatters every method:
the best trial (as the paper reports it), the recommended gait re-run on fresh noise, and the
model's own estimate there (the GP posterior mean).
"""

from __future__ import annotations

import base64
import html
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import figures
from .campaign import Condition
from .runner import CampaignRun, iter_summaries
from .stats import Summary, Test, mann_whitney, summarise

PAPER_RATIOS = {
    "rigid / soft": (7.1 / 11.5, "bo-prior/rigid", "bo-prior/intact"),
    "damaged / intact": (6.5 / 11.5, "bo-prior/damaged", "bo-prior/intact"),
    "prior / random": (11.5 / 5.4, "bo-prior/intact", "random/intact"),
}
MEASURES = {
    "best trial": "best_trial_cm_s",
    "re-measured on fresh noise": "remeasured_mean_cm_s",
    "model estimate": "estimate_cm_s",
}


@dataclass
class ConditionData:
    condition: Condition
    summaries: list[dict[str, Any]] = field(default_factory=list)
    X: list[list[float]] = field(default_factory=list)
    y: list[float] = field(default_factory=list)

    def values(self, key: str) -> list[float]:
        return [s[key] for s in self.summaries if s.get(key) is not None]


def collect(run: CampaignRun) -> dict[str, ConditionData]:
    """Every finished replicate's summary and trials, by condition."""
    from ..journal import read_records

    data = {c.name: ConditionData(c) for c in run.campaign.conditions}
    for cond, rep, summary in iter_summaries(run):
        d = data[cond.name]
        d.summaries.append(summary)
        # read, not taken: a worker of a live campaign may still hold a run it just finished
        for r in read_records(run.run_dir(cond, rep)):
            if r.value is not None:
                d.X.append(list(r.x))
                d.y.append(r.value)
    return data


def incompleteness(run: CampaignRun) -> str | None:
    """What a report of this campaign lacks, in a sentence, or None if it lacks nothing."""
    finished, total = run.finished()
    holder = run.holder()
    if finished == total and holder is None:
        return None
    text = f"incomplete: {finished} of {total} replicates finished"
    if holder is not None:
        text += f"; the campaign is still running ({holder})"
    else:
        text += f"; continue it with tensegrity experiment --resume {run.directory}"
    return text + ". The tables and figures cover the finished replicates only"


def amplitudes(run: CampaignRun) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    for robot in run.campaign.amplitude_robots:
        folder = run.directory / "amplitude" / robot.replace(":", "_")
        values = []
        for chunk in sorted(folder.glob("chunk*.json")):
            values += [g["amplitude_cm"] for g in json.loads(chunk.read_text())["gaits"]]
        out[robot] = values
    return out


def _fmt(s: Summary) -> str:
    return "-" if s.n == 0 else s.text(1)


def tests(data: dict[str, ConditionData], key: str) -> list[Test]:
    out = []
    for a, b in itertools.combinations(data, 2):
        out.append(mann_whitney(a, data[a].values(key), b, data[b].values(key)))
    return out


#: the fraction of the best speed known on a robot that "found a good gait" means
REACH_FRACTION = 0.9


def trials_to_reach(curve: list[float], level: float) -> int | None:
    """The first trial (1-based) whose best speed so far is at least `level`; None: never."""
    for i, v in enumerate(curve, 1):
        if v is not None and v >= level:
            return i
    return None


def reach_table(data: dict[str, ConditionData], trials: int) -> tuple[list[str], list[Test]]:
    """Markdown rows: per robot with more than one condition, the trials each condition's
    replicates took to reach REACH_FRACTION of the best speed known there (the highest
    re-measured speed of any replicate on that robot), and Mann-Whitney tests between the
    conditions of a robot (a replicate that never reached it counts as trials + 1)."""
    robots: dict[str, list[str]] = {}
    for n, d in data.items():
        robots.setdefault(d.condition.robot, []).append(n)
    rows: list[str] = []
    out: list[Test] = []
    for robot, names in robots.items():
        if len(names) < 2:
            continue
        best = max((v for n in names for v in data[n].values("remeasured_mean_cm_s")), default=0)
        if not best > 0:
            continue
        level = REACH_FRACTION * best
        counts = {}
        for n in names:
            reach = [trials_to_reach(s["curve_cm_s"], level) for s in data[n].summaries]
            counts[n] = [trials + 1 if r is None else r for r in reach]
            got = [r for r in reach if r is not None]
            med = summarise(counts[n])
            rows.append(
                f"| {robot} | {n} | {best:.2f} | {len(got)} of {len(reach)} | "
                + ("-" if med.n == 0 else med.text(0))
                + " |"
            )
        for a, b in itertools.combinations(names, 2):
            out.append(mann_whitney(a, counts[a], b, counts[b]))
    return rows, out


def prior_profile_grid(bins: int = 25) -> tuple[np.ndarray, np.ndarray]:
    """The corner prior of the paper profile, in cm/s, at the centres of a bins^3 grid."""
    from ..learn import get_profile
    from ..learn.gp import SquaredExponential
    from ..learn.means import corner_prior

    p = get_profile("paper")
    prior = corner_prior(
        SquaredExponential(p.length_scale, 1.0),
        p.prior_corner_value,
        p.prior_centre_value,
        p.prior_noise_var,
        p.prior_constant,
        p.jitter,
    )
    c = (np.arange(bins) + 0.5) / bins
    X = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)
    return X, prior(X) / p.y_scale


def write_report(directory: str | Path) -> dict[str, Path]:
    """Figures (PNG and SVG), report.md and report.html in DIR/report/."""
    run = CampaignRun.open(directory)
    c = run.campaign
    out = run.directory / "report"
    out.mkdir(exist_ok=True)
    data = collect(run)
    names = [cond.name for cond in c.conditions]
    colour = figures.colours(names)
    images: list[tuple[str, Path]] = []

    box = {
        m: {n: data[n].values(k) for n in names}
        for m, k in MEASURES.items()
        if k != "estimate_cm_s"
    }
    paper = {n: data[n].condition.paper for n in names if data[n].condition.paper}
    images.append(
        ("Speed after the last trial", figures.box_plots(box, colour, out, "speed", paper)[0])
    )
    by_robot: dict[str, dict[str, list[list[float]]]] = {}
    by_algorithm: dict[str, dict[str, list[list[float]]]] = {}
    for n in names:
        cond = data[n].condition
        curves = [s["curve_cm_s"] for s in data[n].summaries]
        by_robot.setdefault(f"robot {cond.robot}", {})[n] = curves
        by_algorithm.setdefault(f"algorithm {cond.algorithm}", {})[n] = curves
    panels = {k: v for k, v in {**by_robot, **by_algorithm}.items() if len(v) > 1}
    if not panels:
        panels = {"all": {n: [s["curve_cm_s"] for s in data[n].summaries] for n in names}}
    images.append(
        (
            "Learning curves (median, 25th-75th percentile)",
            figures.learning_curves(panels, colour, out)[0],
        )
    )
    robots: dict[str, tuple[list, list]] = {}
    for n in names:
        X, y = robots.setdefault(data[n].condition.robot, ([], []))
        X += data[n].X
        y += data[n].y
    for robot, (X, y) in robots.items():
        if X:
            slug = robot.replace(":", "_").replace("/", "_").replace(".", "_")
            images.append(
                (
                    f"Performance profiles, {robot} (every trial of every condition)",
                    figures.profiles(
                        np.array(X),
                        np.array(y),
                        out,
                        f"profiles_{slug}",
                        f"{robot}: best speed, max over the third motor",
                    )[0],
                )
            )
    Xp, yp = prior_profile_grid()
    images.append(
        (
            "Performance profiles of the prior itself",
            figures.profiles(
                Xp, yp, out, "profiles_prior", "the corner prior (paper profile), cm/s"
            )[0],
        )
    )
    amp = amplitudes(run)
    if amp:
        images.append(
            ("Strut-end amplitude", figures.amplitude(amp, {}, out, c.amplitude_paper)[0])
        )

    md = [f"# Campaign {c.name}", ""]
    missing = incompleteness(run)
    if missing:
        md += [f"**{missing[0].upper()}{missing[1:]}.**", ""]
    md += [
        f"{c.replicates} replicates of {c.trials} trials per condition, campaign seed "
        f"{c.seed}; each replicate's recommended gait re-run {c.remeasure} times on fresh "
        "noise. Speeds in cm/s: median [5th, 95th percentile] over replicates.",
        "",
    ]
    md += [
        "| condition | best trial | re-measured | model estimate | paper (real robot) | "
        "trials stopped on yaw |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for n in names:
        d = data[n]
        stops = sum(s["stopped_on_yaw"] for s in d.summaries)
        tried = sum(s["trials"] for s in d.summaries) or 1
        paper = d.condition.paper
        md.append(
            f"| {n} | {_fmt(summarise(d.values('best_trial_cm_s')))} | "
            f"{_fmt(summarise(d.values('remeasured_mean_cm_s')))} | "
            f"{_fmt(summarise(d.values('estimate_cm_s')))} | "
            f"{'-' if paper is None else f'{paper[0]} [{paper[1]}, {paper[2]}]'} | "
            f"{100 * stops / tried:.0f}% |"
        )
    ratio_rows = []
    for label, (paper_ratio, num, den) in PAPER_RATIOS.items():
        if num in data and den in data:
            row = [label]
            for key in ("best_trial_cm_s", "remeasured_mean_cm_s"):
                a = summarise(data[num].values(key)).median
                b = summarise(data[den].values(key)).median
                row.append(f"{a / b:.2f}" if b and np.isfinite(a / b) else "-")
            ratio_rows.append(row + [f"{paper_ratio:.2f}"])
    if ratio_rows:
        md += [
            "",
            "| ratio of medians | best trial | re-measured | paper |",
            "| --- | --- | --- | --- |",
        ]
        md += [f"| {' | '.join(r)} |" for r in ratio_rows]
    for label, key in (("best trial", "best_trial_cm_s"), ("re-measured", "remeasured_mean_cm_s")):
        md += [
            "",
            f"Two-tailed Mann-Whitney U tests ({label}):",
            "",
            "| a | b | U | p | |",
            "| --- | --- | --- | --- | --- |",
        ]
        for t in tests(data, key):
            md.append(f"| {t.a} | {t.b} | {t.u:.1f} | {t.p:.2g} | {t.stars} |")
    reach_rows, reach_tests = reach_table(data, c.trials)
    if reach_rows:
        pct = round(100 * REACH_FRACTION)
        md += [
            "",
            f"Trials to reach {pct}% of the best speed known on the robot (the highest "
            f"re-measured speed of any of its replicates), median [5th, 95th percentile]; a "
            f"replicate that never reached it counts as {c.trials + 1}:",
            "",
            f"| robot | condition | best known (cm/s) | reached {pct}% | trials to reach |",
            "| --- | --- | --- | --- | --- |",
            *reach_rows,
            "",
            "Two-tailed Mann-Whitney U tests (trials to reach):",
            "",
            "| a | b | U | p | |",
            "| --- | --- | --- | --- | --- |",
        ]
        md += [f"| {t.a} | {t.b} | {t.u:.1f} | {t.p:.2g} | {t.stars} |" for t in reach_tests]
    if amp:
        md += ["", "| strut-end amplitude (cm) | random gaits | paper |", "| --- | --- | --- |"]
        for robot, values in amp.items():
            paper = c.amplitude_paper.get(robot)
            md.append(
                f"| {robot} | {_fmt(summarise(values))} | "
                f"{'-' if not paper else f'{paper[0]} [{paper[1]}, {paper[2]}]'} |"
            )
    md += [""]
    for title, path in images:
        md += [f"## {title}", "", f"![{title}]({path.name})", ""]
    (out / "report.md").write_text("\n".join(md), encoding="utf-8")
    (out / "report.html").write_text(_html(md, images), encoding="utf-8")
    return {
        "markdown": out / "report.md",
        "html": out / "report.html",
        "directory": out,
        "incomplete": missing,
    }


def _html(md: list[str], images: list[tuple[str, Path]]) -> str:
    """The same report as one HTML page with the figures inline (PNG, base64)."""
    body = []
    table: list[str] = []

    def flush() -> None:
        if table:
            rows = [r.strip("|").split("|") for r in table if not set(r) <= set("|- ")]
            head, *rest = rows
            body.append(
                "<table><tr>"
                + "".join(f"<th>{html.escape(h.strip())}</th>" for h in head)
                + "</tr>"
            )
            for r in rest:
                body.append(
                    "<tr>" + "".join(f"<td>{html.escape(x.strip())}</td>" for x in r) + "</tr>"
                )
            body.append("</table>")
            table.clear()

    inline = {p.name: p for _, p in images}
    for line in md:
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("!["):
            name = line[line.rindex("(") + 1 : -1]
            data = base64.b64encode(inline[name].read_bytes()).decode()
            body.append(f'<img alt="{html.escape(name)}" src="data:image/png;base64,{data}">')
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    flush()
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:"
        "collapse}td,th{border:1px solid #ccc;padding:2px 8px}img{max-width:100%}"
    )
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>report</title><style>"
        f"{style}</style></head><body>{''.join(body)}</body></html>\n"
    )
