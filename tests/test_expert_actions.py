"""The scripted experts act exactly as when the committed expert entries were run: a fresh episode's
actions equal the entry's action log bit for bit (so the entries keep replaying, and demonstrations made
by the experts stay the same). Compared without rendering: the experts read only privileged state."""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from slim_envs import protocol
from slim_envs.env import make
from slim_envs.evaluation.episode import EpisodeKey, run_episode
from slim_envs.experts import ExpertPolicy

SUBMISSIONS = Path(__file__).resolve().parents[1] / "leaderboard" / "submissions"
NOMINAL_GRID, EXTENDED_GRID = "expert", "expert-extended"
# One condition off nominal per task, chosen among those that reach the expert (a privileged reader is
# blind to camera, language, noise and appearance): a moved start pose, other physics, extra objects.
OFF_NOMINAL = {"carrot_in_bowl": (EXTENDED_GRID, "dynamics"), "plate_stack": (EXTENDED_GRID, "robot_init"),
               "toast_to_plate": (NOMINAL_GRID, "distractor"), "block_stack": (EXTENDED_GRID, "dynamics"),
               "wipe_board": (EXTENDED_GRID, "robot_init")}
SWEEP_TRIALS = (0, 1, 2)   # the slow sweep: these trials of every cell of both entries


@lru_cache(maxsize=None)
def committed_episodes(entry: str) -> dict[tuple[str, str, int], dict]:
    results = json.loads((SUBMISSIONS / entry / "results.json").read_text())
    return {(r["task"], r["condition"], r["trial"]): r for r in results["per_episode"]}


def committed_actions(entry: str, task: str, condition: str, trial: int) -> np.ndarray:
    rec = committed_episodes(entry)[(task, condition, trial)]
    return np.load(SUBMISSIONS / entry / rec["actions_path"], allow_pickle=False)


def expert_actions(task: str, condition: str, trial: int) -> np.ndarray:
    env = make(task, condition, trial, render=False)
    try:
        record = run_episode(env, ExpertPolicy(), EpisodeKey(task, condition, trial), record_actions=True,
                             policy_timeout_s=None)
    finally:
        env.close()
    assert record["error"] is None, record["error"]
    return record["_actions"]


def assert_same_actions(entry: str, task: str, condition: str, trial: int) -> None:
    got, want = expert_actions(task, condition, trial), committed_actions(entry, task, condition, trial)
    where = f"{entry} {task}/{condition}/{trial}"
    assert got.shape == want.shape, f"{where}: {got.shape} actions now, {want.shape} committed"
    differs = np.flatnonzero(np.any(got != want, axis=1))
    assert got.dtype == want.dtype and differs.size == 0 and np.array_equal(got, want), (
        f"{where}: {differs.size} of {len(want)} actions differ, the first at step {differs[:1]}")


@pytest.mark.parametrize("task", protocol.TASKS)
def test_nominal_trial_0_equals_the_committed_log(task):
    assert_same_actions(NOMINAL_GRID, task, "nominal", 0)


@pytest.mark.parametrize("task", protocol.TASKS)
def test_one_condition_off_nominal_equals_the_committed_log(task):
    entry, condition = OFF_NOMINAL[task]
    assert_same_actions(entry, task, condition, 0)


def _sweep_cases() -> list[tuple[str, str, str, int]]:
    return [(entry, task, condition, trial)
            for entry in (NOMINAL_GRID, EXTENDED_GRID)
            for (task, condition, trial) in sorted(committed_episodes(entry)) if trial in SWEEP_TRIALS]


@pytest.mark.slow
@pytest.mark.parametrize("entry, task, condition, trial", _sweep_cases())
def test_every_cell_of_both_grids_equals_the_committed_logs(entry, task, condition, trial):
    assert_same_actions(entry, task, condition, trial)
