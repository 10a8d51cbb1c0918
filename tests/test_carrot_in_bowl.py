"""carrot_in_bowl milestones on hand-placed states (no expert involved)."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.tasks.layout import place_on_table
from tests.helpers.sim import settle


@pytest.fixture()
def env():
    e = make("carrot_in_bowl", trial=0, render=False)
    e.reset()
    yield e
    e.close()


def test_carrot_on_the_table_scores_nothing(env):
    flags = settle(env, 10)
    assert flags == {"carrot_grasped": False, "carrot_in_bowl": False}
    assert env.task.score == 0.0


def test_carrot_resting_in_the_bowl_is_success(env):
    task, physics = env.task, env.physics
    bowl_pos, _ = task.object_pose(physics, "bowl")
    place_on_table(physics, task, "carrot", bowl_pos[:2], yaw=0.3, z=0.05)   # dropped just above the bowl floor
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    flags = settle(env, 30)
    assert flags["carrot_in_bowl"] and not flags["carrot_grasped"]
    assert env.task.score == 1.0 and "carrot_in_bowl" in env.task.reached


def test_carrot_beside_the_bowl_is_not_success(env):
    task, physics = env.task, env.physics
    bowl_pos, _ = task.object_pose(physics, "bowl")
    place_on_table(physics, task, "carrot", bowl_pos[:2] + np.array([0.13, 0.0]), yaw=np.pi / 2,
                   z=task.carrot_spec.dims["radius"] + 0.001)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    assert not settle(env, 20)["carrot_in_bowl"]


def test_carrot_held_in_the_hand_is_grasped(env):
    """Put the carrot between the open fingers with gravity off, close the hand, turn gravity on."""
    task, physics = env.task, env.physics
    model = physics.model.ptr
    tcp, rot = task.robot.tcp_pose(physics)
    # The closed fingertips meet ~2 cm behind the tool site (toward the palm) and 1.3 cm along its -y
    # axis; the carrot lies along that axis, across the closing direction.
    centre = tcp - 0.013 * rot[:, 1] - 0.02 * rot[:, 2]
    yaw = np.arctan2(rot[1, 1], rot[0, 1])
    place_on_table(physics, task, "carrot", centre[:2], yaw=yaw, z=centre[2])
    mujoco.mj_forward(model, physics.data.ptr)
    gravity = model.opt.gravity.copy()
    model.opt.gravity[:] = 0
    settle(env, 25, gripper=1.0)
    model.opt.gravity[:] = gravity
    flags = settle(env, 20, gripper=1.0)
    pos, _ = task.object_pose(physics, "carrot")
    assert pos[2] > 0.2, "the carrot fell out of the hand"
    assert flags["carrot_grasped"] and not flags["carrot_in_bowl"]
    assert task.score == 0.5
