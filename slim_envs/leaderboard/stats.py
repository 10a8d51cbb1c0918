"""Statistics of the board: paired bootstrap intervals of progress, Wilson intervals of the success rate
and the paired comparison of two entries.

The unit of resampling is a trial of a task: trial i of a task is one object layout played in every
condition (paired twins), so its conditions are resampled together, and trials are resampled within each
task so every bootstrap replicate keeps the grid's task mix. Comparisons pair the two entries on the
episodes they share (same task, condition and trial, hence the same seeds).
"""
from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from slim_envs.evaluation.results import BOOTSTRAP_SAMPLES, FULL_SCORE, LEVEL, PAIRED_SEED, bootstrap_means, \
    paired_intervals, percentile_interval, resample_index, wilson_ci
from slim_envs.leaderboard.grid import Grid

PERMUTATION_SAMPLES = 20000
EXACT_PERMUTATION_MAX = 16       # up to 2^16 sign patterns are enumerated; beyond, Monte Carlo
SEED = PAIRED_SEED   # results.json's intervals use the same procedure and seed (evaluation.results)
_Z_ALPHA, _Z_POWER = 1.959964, 0.841621   # two-sided 5% test, 80% power


def score_array(scores: dict, grid: Grid) -> np.ndarray:
    """Scores as (tasks, conditions, trials); every key of the grid must be present."""
    return np.array([[[scores[(t, c, i)] for i in range(grid.trials)] for c in grid.conditions]
                     for t in grid.tasks], dtype=float)




@dataclasses.dataclass(frozen=True)
class Summary:
    overall: float
    overall_ci: tuple[float, float]
    by_condition: dict          # condition -> progress
    by_condition_ci: dict       # condition -> (lo, hi)
    by_task: dict               # task -> progress
    grid: dict                  # task -> condition -> progress
    # Success rate: % of trials that scored 1 (the task completed), with 95% Wilson score intervals.
    success: float
    success_ci: tuple[float, float]
    success_by_condition: dict      # condition -> %
    success_by_condition_ci: dict   # condition -> (lo, hi)
    success_by_task: dict           # task -> %


def _success(done: np.ndarray) -> tuple[float, tuple[float, float]]:
    """(% of True, its Wilson interval) of an array of completed-or-not trials."""
    lo, hi = wilson_ci(int(done.sum()), int(done.size))
    return float(done.mean() * 100.0), (lo, hi)


def summarize(scores: dict, grid: Grid, samples: int = BOOTSTRAP_SAMPLES, seed: int = SEED) -> Summary:
    """Progress overall, per condition and per task, with paired bootstrap intervals, and the success rate
    beside it (from the same scores: a trial succeeded when it scored 1)."""
    arr = score_array(scores, grid)                       # (T, C, N)
    overall_ci, per_condition_ci = paired_intervals(arr, samples, seed)
    by_cond_ci = dict(zip(grid.conditions, per_condition_ci))
    done = arr >= FULL_SCORE                              # (T, C, N) completed
    by_cond_success = {c: _success(done[:, j, :]) for j, c in enumerate(grid.conditions)}
    success, success_ci = _success(done)
    return Summary(
        overall=float(arr.mean() * 100.0),
        overall_ci=overall_ci,
        by_condition={c: float(arr[:, j, :].mean() * 100.0) for j, c in enumerate(grid.conditions)},
        by_condition_ci=by_cond_ci,
        by_task={t: float(arr[k].mean() * 100.0) for k, t in enumerate(grid.tasks)},
        grid={t: {c: float(arr[k, j].mean() * 100.0) for j, c in enumerate(grid.conditions)}
              for k, t in enumerate(grid.tasks)},
        success=success, success_ci=success_ci,
        success_by_condition={c: v[0] for c, v in by_cond_success.items()},
        success_by_condition_ci={c: v[1] for c, v in by_cond_success.items()},
        success_by_task={t: float(done[k].mean() * 100.0) for k, t in enumerate(grid.tasks)},
    )


def shared_grid(a: Grid, b: Grid) -> Grid:
    """The episodes two entries both ran (grids are rectangular, so the intersection is too)."""
    return Grid(tuple(t for t in a.tasks if t in b.tasks), tuple(c for c in a.conditions if c in b.conditions),
                min(a.trials, b.trials))


def sign_flip_p(diffs: np.ndarray, samples: int = PERMUTATION_SAMPLES, seed: int = SEED) -> float:
    """Two-sided p of a paired sign-flip permutation test of mean(diffs) = 0 (exact for few non-zero pairs)."""
    d = np.asarray(diffs, float)
    d = d[d != 0]   # a zero difference is the same under either sign
    if d.size == 0:
        return 1.0
    observed = abs(d.mean()) * d.size
    tol = 1e-9 * max(1.0, observed)
    if d.size <= EXACT_PERMUTATION_MAX:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=d.size)))
        return float(np.mean(np.abs(signs @ d) >= observed - tol))
    signs = np.random.default_rng(seed).choice((1.0, -1.0), size=(samples, d.size))
    hits = int(np.sum(np.abs(signs @ d) >= observed - tol))
    return (hits + 1) / (samples + 1)


def paired_difference(units: np.ndarray, samples: int = BOOTSTRAP_SAMPLES,
                      seed: int = SEED) -> tuple[float, tuple[float, float], float]:
    """(T, N) paired differences per trial -> (100 x their mean, its 95% paired bootstrap interval, the
    two-sided sign-flip p). Shared by ``compare`` (entry A - entry B) and ``ood`` (condition - nominal)."""
    idx = resample_index(units.shape[0], units.shape[1], samples, seed)
    flat = units.ravel()
    return float(flat.mean() * 100.0), percentile_interval(bootstrap_means(units, idx)), sign_flip_p(flat, seed=seed)


@dataclasses.dataclass(frozen=True)
class Comparison:
    grid: Grid
    a: float                     # progress of A on the shared grid
    b: float
    diff: float                  # A - B, progress points
    ci: tuple[float, float]
    p: float
    units: int                   # paired trials (task, trial)
    a_better: int                # trials where A's mean over conditions is higher
    b_better: int
    trials_needed: int | None    # trials per task for 80% power at this difference (None: not estimable)

    @property
    def resolved(self) -> bool:
        return self.p < 1 - LEVEL and not (self.ci[0] <= 0.0 <= self.ci[1])


def compare(a_scores: dict, a_grid: Grid, b_scores: dict, b_grid: Grid, samples: int = BOOTSTRAP_SAMPLES,
            seed: int = SEED) -> Comparison:
    grid = shared_grid(a_grid, b_grid)
    if len(grid) == 0:
        raise ValueError("the two entries share no episode (no common task, condition and trial)")
    a, b = score_array(a_scores, grid), score_array(b_scores, grid)
    units = (a - b).mean(axis=1)                           # (T, N) paired differences per trial
    diff, ci, p = paired_difference(units, samples, seed)
    flat = units.ravel()
    sd = float(flat.std(ddof=1)) if flat.size > 1 else 0.0
    needed = None
    if diff != 0.0 and sd > 0.0:
        needed = math.ceil(((_Z_ALPHA + _Z_POWER) * sd * 100.0 / abs(diff)) ** 2 / len(grid.tasks))
    return Comparison(grid=grid, a=float(a.mean() * 100.0), b=float(b.mean() * 100.0), diff=diff,
                      ci=ci, p=p,
                      units=int(flat.size), a_better=int(np.sum(flat > 0)), b_better=int(np.sum(flat < 0)),
                      trials_needed=needed)
