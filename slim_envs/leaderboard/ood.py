"""``leaderboard ood ENTRY``: each perturbation against nominal on the same trials (the paper's OOD comparison).

Trial i of a task has one object layout in every condition, so "background minus nominal" is a paired
difference per trial: the layout's difficulty cancels and only the perturbation is left. Intervals are the
board's paired bootstrap (trials resampled within each task, conditions together; slim_envs.leaderboard.stats)
and p is its sign-flip permutation test. ENTRY is a board entry (id or unique name) or a results.json (or
its run directory), so a run can be read before it is submitted.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from slim_envs.leaderboard.grid import Grid
from slim_envs.leaderboard.stats import BOOTSTRAP_SAMPLES, SEED, paired_difference, score_array

REFERENCE = "nominal"


@dataclasses.dataclass(frozen=True)
class ConditionEffect:
    condition: str
    progress: float                  # 100 x mean score under the condition
    nominal: float                   # ... under nominal, on the same trials
    diff: float                      # condition - nominal, progress points
    ci: tuple[float, float]          # 95% paired bootstrap interval of diff
    p: float                         # paired sign-flip test of diff = 0
    worse: int                       # trials scoring lower than their nominal twin
    better: int
    by_task: dict                    # task -> condition - nominal


def condition_effects(scores: dict, grid: Grid, samples: int = BOOTSTRAP_SAMPLES,
                      seed: int = SEED) -> list[ConditionEffect]:
    """One effect per non-nominal condition of ``grid`` (which must include nominal)."""
    if REFERENCE not in grid.conditions:
        raise ValueError(f"the grid has no {REFERENCE!r} condition to compare against "
                         f"(conditions: {', '.join(grid.conditions)})")
    if len(grid.conditions) < 2:
        raise ValueError(f"the grid has only {REFERENCE!r}: run more conditions (e.g. --conditions all) to "
                         "compare against it")
    arr = score_array(scores, grid)                                   # (T, C, N)
    ref = arr[:, grid.conditions.index(REFERENCE), :]                 # (T, N)
    out = []
    for j, condition in enumerate(grid.conditions):
        if condition == REFERENCE:
            continue
        units = arr[:, j, :] - ref                                    # (T, N) paired differences
        diff, ci, p = paired_difference(units, samples, seed)
        out.append(ConditionEffect(
            condition=condition, progress=float(arr[:, j, :].mean() * 100.0), nominal=float(ref.mean() * 100.0),
            diff=diff, ci=ci, p=p, worse=int(np.sum(units < 0)), better=int(np.sum(units > 0)),
            by_task={t: float(units[k].mean() * 100.0) for k, t in enumerate(grid.tasks)}))
    return out


def format_effects(effects: list[ConditionEffect], grid: Grid, title: str) -> str:
    lines = [title, f"grid: {grid.describe()}; each condition minus nominal on the same {grid.trials} trials per task",
             "", f"{'condition':<12} {'progress':>8} {'nominal':>8} {'diff':>7}  {'95% paired CI':<17} {'p':>7}  "
             f"{'worse/better':>12}  per task (condition - nominal)"]
    for e in effects:
        per_task = " ".join(f"{t}={d:+.0f}" for t, d in e.by_task.items())
        lines.append(f"{e.condition:<12} {e.progress:8.1f} {e.nominal:8.1f} {e.diff:+7.1f}  "
                     f"[{e.ci[0]:+6.1f}, {e.ci[1]:+6.1f}]  {e.p:7.3g}  {e.worse:>5}/{e.better:<6}  {per_task}")
    return "\n".join(lines)


def _from_results(path: Path) -> tuple[dict, Grid, str]:
    file = path / "results.json" if path.is_dir() else path
    try:
        results = json.loads(file.read_text())
        episodes = results["per_episode"]
        scores = {(e["task"], e["condition"], int(e["trial"])): float(e["score"]) for e in episodes
                  if e.get("error") is None}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{file}: not a readable results.json ({type(exc).__name__}: {exc})") from None
    tasks = tuple(dict.fromkeys(t for t, _, _ in scores))
    conditions = tuple(dict.fromkeys(c for _, c, _ in scores))
    trials = min(sum(1 for k in scores if k[0] == t and k[1] == c) for t in tasks for c in conditions)
    grid = Grid(tasks, conditions, trials)
    missing = [k for k in ((t, c, i) for t in tasks for c in conditions for i in range(trials)) if k not in scores]
    if missing:
        raise ValueError(f"{file}: the grid is not rectangular over trials 0..{trials - 1} (missing or errored: "
                         f"{', '.join(map(str, missing[:5]))}{' ...' if len(missing) > 5 else ''})")
    return scores, grid, str(results.get("policy", {}).get("name") or file)


def report(engine_factory, ident: str) -> str:
    """Text for ``leaderboard ood``: ``ident`` is a results.json / run directory, else a board entry."""
    path = Path(ident)
    if path.exists():
        scores, grid, name = _from_results(path)
        title = f"{name} ({path})"
    else:
        from slim_envs.leaderboard import storage   # local: sqlalchemy only when reading the board
        with engine_factory() as engine:
            entry = storage.get_entry(engine, ident)
        scores, grid, title = entry.scores, entry.grid, f"#{entry.id} {entry.name}"
    return format_effects(condition_effects(scores, grid), grid, title)
