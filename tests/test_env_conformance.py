"""dm_env's own conformance suite passes on the benchmark environment, privileged facts included, and
the proprio observation is continuous (no quaternion sign flips between consecutive steps)."""
from __future__ import annotations

import unittest

import numpy as np
import pytest
from dm_env import test_utils

import slim_envs
from slim_envs.evaluation.episode import EpisodeKey, run_episode
from slim_envs.policies.spec import load_policy
from slim_envs.spec import PROPRIO_LAYOUT


class CarrotConformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
    """EnvironmentTestMixin checks every observation against observation_spec(), step types, rewards and
    discounts over resets, fresh steps and episodes of random actions."""

    def make_object_under_test(self):
        return slim_envs.make("carrot_in_bowl", image_size=64)

    def make_action_sequence(self):
        rng = np.random.default_rng(0)
        for _ in range(30):
            yield rng.uniform(-1.0, 1.0, 7).astype(np.float32)


@pytest.mark.parametrize("task", slim_envs.TASKS)
def test_observation_spec_describes_every_key_of_every_task(task):
    env = slim_envs.make(task, render=False)
    spec = env.observation_spec()
    obs = env.reset().observation
    assert set(spec) == set(obs)
    assert set(spec["privileged"]) == set(obs["privileged"])
    for key, value in obs["privileged"].items():
        if not isinstance(value, str):
            spec["privileged"][key].validate(np.asarray(value))
    env.close()


def _proprio_trace(task: str, trial: int) -> np.ndarray:
    env = slim_envs.make(task, render=False)
    trace = []
    record = run_episode(env, load_policy("expert"), EpisodeKey(task, "nominal", trial), policy_timeout_s=None,
                         frame_callback=lambda obs: trace.append(obs["proprio"].copy()))
    env.close()
    assert record["score"] == 1.0
    return np.stack(trace)


@pytest.mark.parametrize("task", ["toast_to_plate", "wipe_board"])   # the tasks that turn the tool most
def test_proprio_has_no_jumps_in_an_expert_episode(task):
    trace = _proprio_trace(task, 0)
    quat = dict((name, slice(a, b)) for name, a, b in PROPRIO_LAYOUT)["ee_quat"]
    q = trace[:, quat]
    # A sign flip would jump by up to 2 in one step; the tool turns at most 0.15 rad (0.075 in quaternion
    # units) per control step, and the arm rings a little on top of that.
    assert np.abs(np.diff(q, axis=0)).max() < 0.15
    assert np.abs(np.diff(trace[:, 0:3], axis=0)).max() < 0.05   # metres per step, sanity


def test_substep_check_cadence_must_divide_the_control_step():
    from slim_envs.tasks.base import N_SUBSTEPS, TableTask
    with pytest.raises(TypeError, match="positive divisor"):
        type("Uneven", (TableTask,), {"SUBSTEP_CHECK_EVERY": N_SUBSTEPS + 1})
    with pytest.raises(TypeError, match="positive divisor"):
        type("Zero", (TableTask,), {"SUBSTEP_CHECK_EVERY": 0})
    assert type("Even", (TableTask,), {"SUBSTEP_CHECK_EVERY": 1}).SUBSTEP_CHECK_EVERY == 1
