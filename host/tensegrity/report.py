"""Figures of a run: the learning curve (best speed so far against trial)."""

from __future__ import annotations

from pathlib import Path

from .journal import TrialRecord
from .run import best_so_far


def learning_curve_png(records: list[TrialRecord], path: str | Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = best_so_far(records)
    values = [r.value for r in records if r.value is not None]
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    trials = range(1, len(curve) + 1)
    ax.plot(trials, values, "o", ms=3, color="0.6", label="trial")
    ax.step(trials, curve, where="post", color="C0", lw=2, label="best so far")
    ax.set_xlabel("trial")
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
