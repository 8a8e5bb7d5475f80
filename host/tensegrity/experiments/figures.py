"""The paper's figures: box plots, learning curves, performance profiles, strut-end amplitude.

Every figure is written as PNG and SVG, axes labelled with units, one colour per condition and
the same colour for it in every figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .stats import performance_profile


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _integer_ticks(ax) -> None:
    """Trials are counted: ticks at whole numbers only (never 1.5)."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))


def colours(names: Sequence[str]) -> dict[str, str]:
    """One colour per name, in the campaign's order (matplotlib's tab10)."""
    cycle = [
        "#1f77b4",
        "#ff7f0e",
        "#2ca02c",
        "#d62728",
        "#9467bd",
        "#8c564b",
        "#e377c2",
        "#7f7f7f",
        "#bcbd22",
        "#17becf",
    ]
    return {n: cycle[i % len(cycle)] for i, n in enumerate(names)}


def _save(fig, out: Path, stem: str) -> list[Path]:
    paths = []
    for ext in ("png", "svg"):
        p = out / f"{stem}.{ext}"
        fig.savefig(p, dpi=130 if ext == "png" else None)
        paths.append(p)
    _plt().close(fig)
    return paths


#: how the paper's figures are drawn beside a box: its median, a bar from its 5th to 95th
PAPER_STYLE = {"marker": "D", "color": "black", "ms": 5, "capsize": 3, "lw": 1.2, "zorder": 5}
PAPER_LABEL = "paper (real robot): median, 5th-95th"


def _paper_marks(ax, names: list[str], paper: dict[str, tuple[float, float, float]]) -> bool:
    """The paper's (median, 5th, 95th) drawn just right of each box that has one."""
    drawn = False
    for i, n in enumerate(names, start=1):
        if n in paper:
            med, lo, hi = paper[n]
            ax.errorbar(
                [i + 0.33],
                [med],
                yerr=[[med - lo], [hi - med]],
                fmt="D",
                **{k: v for k, v in PAPER_STYLE.items() if k != "marker"},
                label=None if drawn else PAPER_LABEL,
            )
            drawn = True
    return drawn


def box_plots(
    groups: dict[str, dict[str, list[float]]],
    colour: dict[str, str],
    out: Path,
    stem: str,
    paper: dict[str, tuple[float, float, float]] | None = None,
) -> list[Path]:
    """One panel per measure (e.g. best trial, re-measured); a box per condition: median line,
    IQR box, whiskers to the last point within 1.5 IQR, points beyond them. `paper`: the
    paper's (median, 5th, 95th percentile) by condition, drawn beside its box where a reader
    compares (the tables have them too)."""
    plt = _plt()
    measures = list(groups)
    fig, axes = plt.subplots(
        1, len(measures), figsize=(4.2 * len(measures), 3.6), squeeze=False, sharey=True
    )
    for ax, measure in zip(axes[0], measures, strict=True):
        data = groups[measure]
        names = list(data)
        bp = ax.boxplot(
            [np.asarray(data[n], float) for n in names],
            whis=1.5,
            patch_artist=True,
            flierprops={"marker": "o", "markersize": 3},
            medianprops={"color": "black"},
        )
        for patch, n in zip(bp["boxes"], names, strict=True):
            patch.set_facecolor(colour[n])
            patch.set_alpha(0.75)
        ax.set_xticks(range(1, len(names) + 1), names, rotation=30, ha="right", fontsize=8)
        ax.set_title(measure, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        if paper and _paper_marks(ax, names, paper):
            ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("speed (cm/s)")
    fig.tight_layout()
    return _save(fig, out, stem)


def learning_curves(
    panels: dict[str, dict[str, list[list[float]]]],
    colour: dict[str, str],
    out: Path,
    stem: str = "learning_curves",
) -> list[Path]:
    """Best speed so far after each trial: the median over replicates, with the 25th-75th
    percentile band; one line per condition, one panel per group of conditions."""
    plt = _plt()
    fig, axes = plt.subplots(
        1, len(panels), figsize=(4.6 * len(panels), 3.4), squeeze=False, sharey=True
    )
    for ax, (title, curves) in zip(axes[0], panels.items(), strict=True):
        for name, reps in curves.items():
            n = min((len(c) for c in reps), default=0)
            if n == 0:
                continue
            a = np.array([c[:n] for c in reps], float)
            t = np.arange(1, n + 1)
            q25, med, q75 = np.percentile(a, [25, 50, 75], axis=0)
            ax.plot(t, med, color=colour[name], lw=2, label=name)
            ax.fill_between(t, q25, q75, color=colour[name], alpha=0.2, lw=0)
        ax.set_xlabel("trial")
        _integer_ticks(ax)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel("best speed so far (cm/s)")
    fig.tight_layout()
    return _save(fig, out, stem)


def profiles(
    X: np.ndarray, y: np.ndarray, out: Path, stem: str, title: str, bins: int = 25
) -> list[Path]:
    """Performance profiles (max over the third motor) in three panels."""
    plt = _plt()
    grid = performance_profile(X, y, bins)
    finite = grid[np.isfinite(grid)]
    vmax = float(finite.max()) if finite.size else 1.0
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    fig.subplots_adjust(wspace=0.35, left=0.05, right=0.86, bottom=0.18)
    labels = (("v1", "v2"), ("v1", "v3"), ("v2", "v3"))
    for k, ax in enumerate(axes):
        im = ax.imshow(
            grid[k].T,
            origin="lower",
            extent=(0, 1, 0, 1),
            vmin=0,
            vmax=vmax,
            cmap="viridis",
            aspect="equal",
        )
        ax.set_xlabel(f"{labels[k][0]} (0 full backward, 1 full forward)", fontsize=8)
        ax.set_ylabel(labels[k][1], fontsize=8)
    fig.colorbar(im, ax=axes, label="best speed (cm/s)", shrink=0.85)
    fig.suptitle(title, fontsize=9)
    return _save(fig, out, stem)


def amplitude(
    data: dict[str, list[float]],
    colour: dict[str, str],
    out: Path,
    paper: dict[str, tuple[float, float, float]] | None = None,
) -> list[Path]:
    """The strut-end amplitude of random gaits, a box per robot, the paper's beside it."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(3.6, 3.4))
    names = list(data)
    bp = ax.boxplot(
        [np.asarray(data[n], float) for n in names],
        whis=1.5,
        patch_artist=True,
        flierprops={"marker": "o", "markersize": 3},
        medianprops={"color": "black"},
    )
    for patch, n in zip(bp["boxes"], names, strict=True):
        patch.set_facecolor(colour.get(n, "#7f7f7f"))
        patch.set_alpha(0.75)
    ax.set_xticks(range(1, len(names) + 1), names, fontsize=8)
    if paper and _paper_marks(ax, names, paper):
        ax.legend(fontsize=7, loc="upper right")
    ax.set_ylabel("vertical strut-end amplitude (cm)")
    ax.set_title("random gaits", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, out, "amplitude")


def learning_curve_png(records, path: str | Path, title: str = "") -> Path:
    """One run's learning curve: every trial and the best speed so far."""
    from ..run import best_so_far

    plt = _plt()
    curve = best_so_far(records)
    values = [r.value for r in records if r.value is not None]
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    trials = range(1, len(curve) + 1)
    ax.plot(trials, values, "o", ms=3, color="0.6", label="trial")
    ax.step(trials, curve, where="post", color="C0", lw=2, label="best so far")
    ax.set_xlabel("trial")
    _integer_ticks(ax)
    ax.set_ylabel("speed (cm/s)")
    if title:
        ax.set_title(title, fontsize=9)
    ax.set_xlim(0.5, max(len(curve), 1) + 0.5)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out
