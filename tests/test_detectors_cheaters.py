"""Scripted cheater policies against the detectors (protocol v3): the expert with one step of the task
taken away, acting through env.step like any policy. Each must lose exactly the milestone it skipped, and
the episode trace must say how it failed."""
from __future__ import annotations

import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.evaluation.trace import EpisodeTrace
from slim_envs.experts import ExpertPolicy
from slim_envs.tasks.layout import place_on_table


def play(env, act, trial: int = 0):
    """Run one episode with ``act(observation, env) -> (7,) action``; returns the trace."""
    env.set_trial(trial)
    ts = env.reset()
    trace = EpisodeTrace(env)
    while not ts.last():
        action = act(ts.observation, env)
        ts = env.step(action)
        trace.observe(action)
    return trace


class NeverLetGo:
    """The expert, but once it has pinched the object it keeps the hand closed (hold without release)."""

    def __init__(self, objects):
        self.expert = ExpertPolicy()
        self.expert.reset("")
        self.objects = objects
        self.queue: list = []
        self.gripped = False

    def __call__(self, obs, env):
        if not self.queue:
            self.queue = list(self.expert.act(obs))
        action = np.array(self.queue.pop(0), np.float32)
        task = env.task
        self.gripped |= any(task.held_by_hand(env.physics, task.scene.task_objects[o]) for o in self.objects)
        if self.gripped:
            action[6] = 1.0
        return action


@pytest.mark.parametrize("task_id, objects, half", [("carrot_in_bowl", ("carrot",), "carrot_grasped"),
                                                    ("toast_to_plate", ("toast",), "toast_grasped")])
def test_holding_without_release_never_finishes(task_id, objects, half):
    env = make(task_id, trial=0, render=False)
    try:
        policy = NeverLetGo(objects)
        trace = play(env, policy)
        assert policy.gripped and env.task.score == 0.5 and half in env.task.reached
        assert trace.label(None) in ("timed_out_near_goal", "timed_out_holding")
        assert trace.held_now
    finally:
        env.close()


def test_pushing_the_red_block_against_blue_without_a_grasp_is_not_a_stack():
    """Push without grasp: slide red on the table against blue with the hand's velocity (no pinch): red
    stays on the table beside blue, which is not "red on blue"."""
    env = make("block_stack", trial=0, render=False)
    try:
        env.reset()
        task, physics = env.task, env.physics
        blue = task.object_pose(physics, "blue")[0]
        place_on_table(physics, task, "red", blue[:2] + (0.08, 0.0), z=task.scene.rest_height(physics, task.blocks["red"]))
        dof = task.object_addresses("red")[1]
        trace = EpisodeTrace(env)
        for _ in range(20):
            physics.data.ptr.qvel[dof:dof + 3] = (-0.3, 0.0, 0.0)
            action = np.array([0, 0, 0, 0, 0, 0, -1], np.float32)
            env.step(action)
            trace.observe(action)
        for _ in range(10):
            env.step(np.array([0, 0, 0, 0, 0, 0, -1], np.float32))
        assert task.score == 0.0
        assert trace.label(None) == "never_reached"
    finally:
        env.close()
