"""The experts' recovery paths, which no committed episode takes: plate_stack backs off and plans again when
a plate leaves the hand or does not end up nested, wipe_board starts over when the eraser leaves the hand.
Each is driven by moving an object at a chosen phase; the episode's actions must equal those the experts
took before they were written as phase tables (pinned as sha256 of the float32 actions), and the recovery
must have happened."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.experts import ExpertPolicy

TRIGGER_AFTER = 5          # steps into the trigger phase before the object is moved
KNOCK = np.array([0.03, 0.0, 0.0])   # m: a released plate moved this far off the stack's axis

# name: (task, condition, trial, phase whose name ends so, "home" (object back to its start pose) or
# "knock" (moved by KNOCK), plans made (transfers or restarts), sha256 of the actions)
CASES = {
    "plate_dropped_in_carry": ("plate_stack", "nominal", 0, ":carry", "home", 1,
                               "2e852bc74752025cef2f3ce7e99ccca9ea19a7dfccb412cd5b1b79feef000378"),
    "plate_not_nested": ("plate_stack", "nominal", 1, ":retreat", "knock", 2,
                         "9fe210b41f4e29434e7b2d134cbe7c60051a7ff2e9efd91f8443aa73d181f0c8"),
    "plate_dropped_in_hover": ("plate_stack", "dynamics", 2, ":hover", "home", 1,
                               "f03c7987178b1a8d7a7ac11951d14019a3d8ba1563a33dd10f0c11b308128f69"),
    "eraser_lost_in_sweep": ("wipe_board", "nominal", 0, "sweep", "home", 1,
                             "53b655201f0f3444a7acfa0431b89493482ac081c46cc303925564ee8b7d9813"),
    "eraser_lost_on_the_way": ("wipe_board", "robot_init", 1, "to_board", "home", 1,
                               "d62b83403187aabfa2e7a4568bacdd6eaf026e5ea681101f677332994852a806"),
}
FAST = ("plate_dropped_in_carry", "eraser_lost_in_sweep")


def disturbed_episode(task, condition, trial, trigger, how) -> tuple[np.ndarray, int]:
    """The expert's actions in an episode where one object is moved once, and how many times it recovered."""
    env = make(task, condition, trial, render=False)
    ts = env.reset()
    policy = ExpertPolicy()
    policy.reset(ts.observation["instruction"], seed=env.episode.seeds.policy)
    objects = ("plate_a", "plate_b", "plate_c") if task == "plate_stack" else ("eraser",)
    start = {name: env.task.object_pose(env.physics, name) for name in objects}
    moved, actions, restarts, last_phase = False, [], 0, None
    while not ts.last():
        action = policy.act(ts.observation)[0]
        expert = policy._inner
        phase = expert.phase_name
        restarts += task == "wipe_board" and phase == "approach" and last_phase not in (None, "approach")
        last_phase = phase
        if not moved and phase.endswith(trigger) and expert.phase_steps >= TRIGGER_AFTER:
            name = phase.split(":")[0] if task == "plate_stack" else "eraser"
            pos, quat = start[name] if how == "home" else env.task.object_pose(env.physics, name)
            env.task.set_object_pose(env.physics, name, pos + (KNOCK if how == "knock" else 0.0), quat)
            moved = True
        ts = env.step(action)
        actions.append(np.asarray(action, np.float32))
    env.close()
    assert moved, f"the {trigger} phase never came"
    return np.stack(actions), (expert.replans if task == "plate_stack" else restarts)


def _params():
    return [pytest.param(name, marks=() if name in FAST else pytest.mark.slow) for name in CASES]


@pytest.mark.parametrize("name", _params())
def test_recovery_acts_as_before(name):
    task, condition, trial, trigger, how, recoveries, digest = CASES[name]
    actions, recovered = disturbed_episode(task, condition, trial, trigger, how)
    assert recovered == recoveries
    assert hashlib.sha256(np.ascontiguousarray(actions, np.float32).tobytes()).hexdigest() == digest
