"""Figures for an evaluation: the grouped progress bar chart (in the style of the SLIM paper's figure)
and a contact sheet of one trial under every condition."""
from __future__ import annotations

from pathlib import Path

import numpy as np

CONDITION_COLOURS = {"nominal": "#4C72B0", "background": "#DD8452", "lighting": "#55A868", "distractor": "#C44E52"}


def progress_bar_chart(agg: dict, path: str | Path, title: str = "") -> Path:
    """Progress per task, one bar per condition, plus each task's average over conditions."""
    import matplotlib   # local: matplotlib only for figures
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt   # local: matplotlib only for figures

    tasks = list(agg["grid"]) + ["average"]
    conditions = list(agg["by_condition"])
    width = 0.8 / max(1, len(conditions))
    fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(tasks), 3.6), dpi=120)
    x = np.arange(len(tasks))
    for j, cond in enumerate(conditions):
        values = [agg["grid"][t][cond] for t in agg["grid"]] + [agg["by_condition"][cond]]
        bars = ax.bar(x + (j - (len(conditions) - 1) / 2) * width, values, width * 0.95, label=cond,
                      color=CONDITION_COLOURS.get(cond, None))
        for bar, v in zip(bars, values):
            ax.text(bar.get_x() + bar.get_width() / 2, v + 1.5, f"{v:.0f}", ha="center", va="bottom", fontsize=6)
    ax.set_xticks(x, [t.replace("_", "\n") for t in tasks], fontsize=8)
    ax.set_ylabel("progress (100 x mean score)")
    ax.set_ylim(0, 110)
    ax.spines[["top", "right"]].set_visible(False)
    ax.legend(ncol=len(conditions), fontsize=7, frameon=False, loc="upper center", bbox_to_anchor=(0.5, 1.12))
    if title:
        ax.set_title(title, fontsize=9, pad=18)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def conditions_sheet(tasks, conditions, trial: int, path: str | Path, split: str = "test") -> Path:
    from slim_envs import pictures   # local: MuJoCo only for the conditions sheet
    return pictures.save_png(path, pictures.contact_sheet(tasks, conditions, trial, mode="fast", split=split))
