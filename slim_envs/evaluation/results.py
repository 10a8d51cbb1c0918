"""Aggregation of episode records into results.json, with bootstrap intervals and tables."""
from __future__ import annotations

import numpy as np

from slim_envs import protocol

BOOTSTRAP_SAMPLES = 2000
BOOTSTRAP_SEED = protocol.stable_seed("bootstrap")


def progress(scores) -> float:
    """Progress = 100 x mean trial score."""
    scores = np.asarray(list(scores), float)
    return float(100.0 * scores.mean()) if scores.size else float("nan")


def bootstrap_ci(scores, level: float = 0.95, samples: int = BOOTSTRAP_SAMPLES) -> list[float]:
    """Percentile bootstrap interval of progress (resampling trials), from a fixed seed."""
    scores = np.asarray(list(scores), float)
    if scores.size == 0:
        return [float("nan"), float("nan")]
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    means = scores[rng.integers(0, scores.size, size=(samples, scores.size))].mean(axis=1) * 100.0
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return [round(float(lo), 3), round(float(hi), 3)]


def sort_records(records: list[dict]) -> list[dict]:
    task_order = {t: i for i, t in enumerate(protocol.TASKS)}
    cond_order = {c: i for i, c in enumerate(protocol.CONDITIONS)}
    return sorted(records, key=lambda r: (task_order.get(r["task"], 99), cond_order.get(r["condition"], 99), r["trial"]))


def aggregate(records: list[dict]) -> dict:
    tasks = [t for t in protocol.TASKS if any(r["task"] == t for r in records)]
    conditions = [c for c in protocol.CONDITIONS if any(r["condition"] == c for r in records)]
    scores = lambda pred: [r["score"] for r in records if pred(r)]
    grid = {t: {c: progress(scores(lambda r, t=t, c=c: r["task"] == t and r["condition"] == c))
                for c in conditions} for t in tasks}
    return {
        "overall": progress(scores(lambda r: True)),
        "overall_ci95": bootstrap_ci(scores(lambda r: True)),
        "by_task": {t: progress(scores(lambda r, t=t: r["task"] == t)) for t in tasks},
        "by_condition": {c: progress(scores(lambda r, c=c: r["condition"] == c)) for c in conditions},
        "by_condition_ci95": {c: bootstrap_ci(scores(lambda r, c=c: r["condition"] == c)) for c in conditions},
        "grid": grid,
        "episodes": len(records),
        "errored_episodes": sum(1 for r in records if r.get("error")),
    }


def markdown_table(agg: dict) -> str:
    """Task x condition progress table, with per-task and per-condition means and the overall figure."""
    conditions = list(agg["by_condition"])
    lines = ["| task | " + " | ".join(conditions) + " | mean |",
             "|---|" + "---:|" * (len(conditions) + 1)]
    for task, row in agg["grid"].items():
        lines.append(f"| {task} | " + " | ".join(f"{row[c]:.1f}" for c in conditions)
                     + f" | {agg['by_task'][task]:.1f} |")
    lines.append("| **mean** | " + " | ".join(f"{agg['by_condition'][c]:.1f}" for c in conditions)
                 + f" | **{agg['overall']:.1f}** |")
    lo, hi = agg["overall_ci95"]
    lines.append("")
    lines.append(f"Overall progress {agg['overall']:.1f} (95% bootstrap CI {lo:.1f}-{hi:.1f}) over "
                 f"{agg['episodes']} episodes; {agg['errored_episodes']} errored.")
    return "\n".join(lines)
