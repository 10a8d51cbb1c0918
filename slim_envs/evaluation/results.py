"""Aggregation of episode records into results.json, with intervals and tables.

Two figures per group of trials: progress (100 x mean trial score, the ranking metric, with a paired
percentile bootstrap interval) and the success rate (100 x the share of trials with score 1, i.e. the task
completed, with a Wilson score interval). The Wilson interval is the usual one for a binomial proportion:
unlike the normal approximation it stays inside [0, 100] and is not empty at 0 or 100 successes. It
treats the trials as independent, which is right within a condition (every trial a different layout);
the overall figure pools the conditions of a trial (one layout each), so its interval is a little narrow
when a policy succeeds or fails on a layout in every condition alike.

Progress intervals: one procedure, here and on the board (``leaderboard.stats`` calls these functions).
The unit of resampling is a trial of a task (one object layout, played in every condition: paired twins),
so a trial's conditions are resampled together, and trials are resampled within each task so every
replicate keeps the grid's task mix; the seed is fixed, so results.md and `leaderboard show` print the same
interval for the same run. Results written before this (no ``aggregate.ci_method``) resampled single
episodes; ``aggregate(..., ci_method=LEGACY_CI_METHOD)`` recomputes theirs, so they still validate.
"""
from __future__ import annotations

import math

import numpy as np

from slim_envs import protocol

BOOTSTRAP_SAMPLES = 2000
BOOTSTRAP_SEED = protocol.stable_seed("bootstrap")   # the legacy per-episode bootstrap's
PAIRED_SEED = protocol.stable_seed("leaderboard-bootstrap")   # the paired one's (the board's since it began)
CI_METHOD = "paired trial bootstrap"
LEGACY_CI_METHOD = "episode bootstrap"   # results written before ci_method: no key in the aggregate
LEVEL = 0.95
FULL_SCORE = protocol.FULL_SCORE
Z_95 = 1.959964   # standard normal quantile for a two-sided 95% interval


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


def resample_index(n_tasks: int, n_trials: int, samples: int = BOOTSTRAP_SAMPLES,
                   seed: int = PAIRED_SEED) -> np.ndarray:
    """(samples, tasks, trials) trial indices drawn with replacement within each task."""
    return np.random.default_rng(seed).integers(0, n_trials, size=(samples, n_tasks, n_trials))


def bootstrap_means(units: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """100 x mean of (tasks, trials) unit values under each replicate of ``idx``."""
    tasks = np.arange(units.shape[0])[None, :, None]
    return units[tasks, idx].mean(axis=(1, 2)) * 100.0


def percentile_interval(means: np.ndarray, level: float = LEVEL) -> tuple[float, float]:
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return round(float(lo), 3), round(float(hi), 3)


def paired_intervals(arr: np.ndarray, samples: int = BOOTSTRAP_SAMPLES,
                     seed: int = PAIRED_SEED) -> tuple[tuple[float, float], list[tuple[float, float]]]:
    """Scores as (tasks, conditions, trials) -> (the overall progress interval, one per condition), each
    resampling trials within tasks with the conditions of a trial together."""
    idx = resample_index(arr.shape[0], arr.shape[2], samples, seed)
    overall = percentile_interval(bootstrap_means(arr.mean(axis=1), idx))
    return overall, [percentile_interval(bootstrap_means(arr[:, j, :], idx)) for j in range(arr.shape[1])]


def score_grid(records: list[dict], tasks, conditions) -> np.ndarray | None:
    """The records' scores as (tasks, conditions, trials), or None when they do not fill a whole grid
    (every task x condition with the same trials 0..N-1)."""
    by_key = {(r["task"], r["condition"], int(r["trial"])): float(r["score"]) for r in records}
    trials = 1 + max((k[2] for k in by_key), default=-1)
    if len(by_key) != len(records) or len(by_key) != len(tasks) * len(conditions) * trials or trials == 0:
        return None
    try:
        return np.array([[[by_key[(t, c, i)] for i in range(trials)] for c in conditions] for t in tasks], float)
    except KeyError:
        return None


def success_rate(scores) -> float:
    """100 x the share of trials that scored 1 (completed the task)."""
    scores = np.asarray(list(scores), float)
    return float(100.0 * np.mean(scores >= FULL_SCORE)) if scores.size else float("nan")


def wilson_ci(successes: int, n: int, z: float = Z_95) -> list[float]:
    """Wilson score interval of a proportion, in percent (3 decimals); NaNs for n = 0."""
    if n == 0:
        return [float("nan"), float("nan")]
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    # Clamped: at 0 or n successes the bound is 0 or 1 analytically, rounding may leave 1e-17 outside.
    return [round(100.0 * max(0.0, centre - half), 3), round(100.0 * min(1.0, centre + half), 3)]


def success_ci(scores) -> list[float]:
    scores = np.asarray(list(scores), float)
    return wilson_ci(int(np.sum(scores >= FULL_SCORE)), int(scores.size))


def sort_records(records: list[dict]) -> list[dict]:
    task_order = {t: i for i, t in enumerate(protocol.TASKS)}
    cond_order = {c: i for i, c in enumerate(protocol.condition_order(r["condition"] for r in records))}
    return sorted(records, key=lambda r: (task_order.get(r["task"], 99), cond_order[r["condition"]], r["trial"]))


def _intervals(records: list[dict], tasks, conditions, ci_method: str) -> tuple[list[float], dict]:
    """(overall interval, {condition: interval}) of progress by ``ci_method``."""
    scores = lambda pred: [r["score"] for r in records if pred(r)]
    arr = score_grid(records, tasks, conditions) if ci_method == CI_METHOD else None
    if ci_method == CI_METHOD and arr is not None:
        overall, per_condition = paired_intervals(arr)
        return list(overall), {c: list(ci) for c, ci in zip(conditions, per_condition)}
    if ci_method not in (CI_METHOD, LEGACY_CI_METHOD):
        raise ValueError(f"unknown interval method {ci_method!r}; known: {CI_METHOD!r}, {LEGACY_CI_METHOD!r}")
    # Records that fill no whole grid (never a run's) have no pairing to keep: single episodes resampled.
    return (bootstrap_ci(scores(lambda r: True)),
            {c: bootstrap_ci(scores(lambda r, c=c: r["condition"] == c)) for c in conditions})


def aggregate(records: list[dict], *, ci_method: str = CI_METHOD) -> dict:
    """The aggregate block of results.json. ``ci_method``: the paired trial bootstrap (what every run
    writes, recorded as ``ci_method``), or the legacy episode bootstrap of results written before it."""
    tasks = [t for t in protocol.TASKS if any(r["task"] == t for r in records)]
    conditions = protocol.condition_order(r["condition"] for r in records)
    scores = lambda pred: [r["score"] for r in records if pred(r)]
    cell = lambda t, c: scores(lambda r: r["task"] == t and r["condition"] == c)
    grid = {t: {c: progress(cell(t, c)) for c in conditions} for t in tasks}
    overall_ci, by_condition_ci = _intervals(records, tasks, conditions, ci_method)
    out = {
        "overall": progress(scores(lambda r: True)),
        "overall_ci95": overall_ci,
        "by_task": {t: progress(scores(lambda r, t=t: r["task"] == t)) for t in tasks},
        "by_condition": {c: progress(scores(lambda r, c=c: r["condition"] == c)) for c in conditions},
        "by_condition_ci95": by_condition_ci,
        "grid": grid,
        "by_grid": by_grid(records),
        "success_rate": success_block(records),
        "episodes": len(records),
        "errored_episodes": sum(1 for r in records if r.get("error")),
    }
    if ci_method == CI_METHOD:
        out["ci_method"] = CI_METHOD
    return out


def by_grid(records: list[dict]) -> dict:
    """Progress over the ranked grid's conditions ("v1") and over the extended grid's ("extended"), for the
    grids the records touch; ``overall`` pools whatever was run, so it compares only equal grids."""
    out = {}
    for grid, ranked in (("v1", True), ("extended", False)):
        scores = [r["score"] for r in records if (r["condition"] in protocol.CONDITIONS) == ranked]
        if scores:
            out[grid] = progress(scores)
    return out


def success_block(records: list[dict]) -> dict:
    """Success rates (score 1) in percent, shaped like the progress figures, with Wilson intervals.
    Results written before success rates were recorded lack this block; it is derived from
    ``per_episode`` alone, so anyone can compute it for them (``leaderboard submit`` does)."""
    tasks = [t for t in protocol.TASKS if any(r["task"] == t for r in records)]
    conditions = protocol.condition_order(r["condition"] for r in records)
    scores = lambda pred: [r["score"] for r in records if pred(r)]
    everything = scores(lambda r: True)
    by_task = {t: scores(lambda r, t=t: r["task"] == t) for t in tasks}
    by_condition = {c: scores(lambda r, c=c: r["condition"] == c) for c in conditions}
    return {
        "overall": success_rate(everything),
        "overall_ci95": success_ci(everything),
        "by_task": {t: success_rate(v) for t, v in by_task.items()},
        "by_task_ci95": {t: success_ci(v) for t, v in by_task.items()},
        "by_condition": {c: success_rate(v) for c, v in by_condition.items()},
        "by_condition_ci95": {c: success_ci(v) for c, v in by_condition.items()},
        "grid": {t: {c: success_rate(scores(lambda r, t=t, c=c: r["task"] == t and r["condition"] == c))
                     for c in conditions} for t in tasks},
    }


def _grid_table(block: dict) -> list[str]:
    """Task x condition table of one figure (progress or success rate), with its row and column means."""
    conditions = list(block["by_condition"])
    lines = ["| task | " + " | ".join(conditions) + " | mean |",
             "|---|" + "---:|" * (len(conditions) + 1)]
    for task, row in block["grid"].items():
        lines.append(f"| {task} | " + " | ".join(f"{row[c]:.1f}" for c in conditions)
                     + f" | {block['by_task'][task]:.1f} |")
    lines.append("| **mean** | " + " | ".join(f"{block['by_condition'][c]:.1f}" for c in conditions)
                 + f" | **{block['overall']:.1f}** |")
    return lines


def markdown_table(agg: dict) -> str:
    """Task x condition tables of progress and of the success rate, with per-task and per-condition means
    and the overall figures. An aggregate without a success block (older results) shows progress only."""
    lo, hi = agg["overall_ci95"]
    lines = ["Progress (100 x mean trial score):", ""] + _grid_table(agg)
    success = agg.get("success_rate")
    if success is not None:
        lines += ["", "Success rate (% of trials with score 1):", ""] + _grid_table(success)
    lines.append("")
    method = "paired bootstrap" if agg.get("ci_method") == CI_METHOD else "bootstrap"
    lines.append(f"Overall progress {agg['overall']:.1f} (95% {method} CI {lo:.1f}-{hi:.1f})"
                 + (f", success rate {success['overall']:.1f}% (95% Wilson CI {success['overall_ci95'][0]:.1f}-"
                    f"{success['overall_ci95'][1]:.1f})" if success is not None else "")
                 + f" over {agg['episodes']} episodes; {agg['errored_episodes']} errored.")
    return "\n".join(lines)
