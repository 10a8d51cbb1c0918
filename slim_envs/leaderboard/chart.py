"""The board's grouped bar chart (PNG): progress overall and per condition, one bar per entry, with the
95% paired bootstrap interval as an error bar.

Built on a bare matplotlib Figure with the Agg canvas, so it never touches pyplot's global backend
(importing code may have chosen its own); math-text parsing is off so a name with '$' is drawn as typed.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from slim_envs.leaderboard.names import cell_text
from slim_envs.leaderboard.board import Board

MAX_BARS = 8          # entries per group; more would be unreadable
LABEL_CHARS = 40


def _label(row, ranked: bool) -> str:
    name = cell_text(row.entry.name, LABEL_CHARS)
    mark = " [P]" if row.entry.uses_privileged else ""
    return f"#{row.entry.id} {name}{mark}" + ("" if ranked else " (not ranked)")


def write_chart(board: Board, path: Path) -> Path:
    import matplotlib   # local: matplotlib only for the chart
    from matplotlib.backends.backend_agg import FigureCanvasAgg   # local: matplotlib only for the chart
    from matplotlib.figure import Figure   # local: matplotlib only for the chart

    rows = [(r, True) for r in board.ranked] + [(r, False) for r in board.not_ranked]
    rows = rows[:MAX_BARS]
    groups = ["overall", *board.conditions]
    with matplotlib.rc_context({"text.parse_math": False, "font.size": 10}):
        fig = Figure(figsize=(10, 4.8), dpi=100)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        x = np.arange(len(groups))
        width = 0.8 / max(1, len(rows))
        for k, (row, ranked) in enumerate(rows):
            s = row.summary
            values = [s.overall] + [s.by_condition.get(c, np.nan) for c in board.conditions]
            cis = [s.overall_ci] + [s.by_condition_ci.get(c, (np.nan, np.nan)) for c in board.conditions]
            lo = [v - c[0] for v, c in zip(values, cis)]
            hi = [c[1] - v for v, c in zip(values, cis)]
            ax.bar(x - 0.4 + width * (k + 0.5), values, width, yerr=[lo, hi], capsize=3,
                   label=_label(row, ranked), hatch=None if ranked else "//", edgecolor="black", linewidth=0.5)
        if not rows:
            ax.text(0.5, 0.5, "no entries yet", ha="center", va="center", transform=ax.transAxes)
        ax.set_xticks(x, groups)
        ax.set_ylim(0, 105)
        ax.set_ylabel("progress (100 x mean trial score)")
        ax.set_title("slim-bench leaderboard: progress with 95% bootstrap intervals")
        ax.grid(axis="y", alpha=0.3)
        if rows:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    return path
