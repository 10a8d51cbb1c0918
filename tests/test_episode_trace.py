"""The per-episode trace (secondary metrics and failure labels, never ranked): what an evaluation records
and how the board summarises it."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.evaluation.episode import EpisodeKey, run_episode
from slim_envs.evaluation.trace import FAILURE_LABELS, FUNNEL, EpisodeTrace, funnel_stages
from slim_envs.leaderboard import failures
from slim_envs.policies.builtin import NoopPolicy
from tests.helpers.attacks import forward, fresh, run


@pytest.fixture(scope="module")
def env():
    e = make("carrot_in_bowl", trial=0, render=False)
    yield e
    e.close()


def test_an_episode_record_carries_metrics_and_one_label(env):
    rec = run_episode(env, NoopPolicy(), EpisodeKey("carrot_in_bowl", "nominal", 0), policy_timeout_s=None)
    m = rec["metrics"]
    assert rec["failure"] == "never_reached"
    assert m["path_length_m"] < 0.01 and m["gripper_switches"] == 0 and m["first_grasp_step"] is None
    assert m["collateral_contact_steps"] == 0 and not m["ever_near_goal"]
    again = run_episode(env, NoopPolicy(), EpisodeKey("carrot_in_bowl", "nominal", 0), policy_timeout_s=None)
    assert again["metrics"] == m          # deterministic: the same episode gives the same numbers


def test_a_finished_episode_is_labelled_success_and_the_funnel_reaches_the_end(env):
    task, physics = fresh(env)
    trace = EpisodeTrace(env)
    bowl = task.object_pose(physics, "bowl")[0]
    task.set_object_pose(physics, "carrot", (bowl[0], bowl[1], 0.06), (1, 0, 0, 0))
    forward(env)
    run(env, 40, trace=trace)
    summary = trace.summary()
    assert summary["failure"] == "success" and summary["metrics"]["ever_near_goal"]
    assert funnel_stages({**summary})["finished"]


def test_the_gripper_switch_count_follows_the_command(env):
    fresh(env)
    trace = EpisodeTrace(env)
    for grip in (-1, -1, 1, 1, -1, 1):
        run(env, 1, np.array([0, 0, 0, 0, 0, 0, grip], np.float32), trace=trace)
    assert trace.counts["gripper_switches"] == 3


def test_summaries_count_labels_and_funnel_shares():
    def rec(task, failure, reach, grasp, near):
        return {"task": task, "condition": "nominal", "failure": failure,
                "metrics": {"first_reach_step": reach, "first_grasp_step": grasp, "ever_near_goal": near,
                            "path_length_m": 1.0, "rms_jerk": 2.0, "gripper_switches": 2,
                            "collateral_contact_steps": 0, "max_contact_force_n": 10.0, "joint_limit_steps": 0}}
    records = [rec("carrot_in_bowl", "success", 3, 5, True), rec("carrot_in_bowl", "never_reached", None, None, False),
               rec("carrot_in_bowl", "grasped_then_dropped", 4, 9, False),
               rec("wipe_board", "placed_short", 2, 3, True), {"task": "wipe_board", "condition": "nominal"}]
    (carrot, wipe) = failures.summarize(records)
    assert carrot.episodes == 3 and wipe.episodes == 1          # the record without metrics is left out
    assert carrot.funnel == pytest.approx({"reached": 2 / 3, "grasped": 2 / 3, "near_goal": 1 / 3, "finished": 1 / 3})
    assert carrot.labels == Counter({"success": 1, "never_reached": 1, "grasped_then_dropped": 1})
    text = failures.format_text("x", [carrot, wipe])
    assert "never_reached 1" in text and "placed_short 1" in text
    assert failures.format_text("y", []).endswith(failures.NO_METRICS)
    assert set(FUNNEL) == set(carrot.funnel) and "success" in FAILURE_LABELS
    assert failures.summarize(records, conditions=["lighting"]) == []
