"""The end-effector controller through the 7-D action: deltas are reached, poses held, limits respected.

Tolerances are from measurements at the home pose (tool centre ~(0, 0.40, 0.30), pointing down). At 1 cm
per step the arm keeps up along x and y (reaches 9.6-10.0 cm of 10) but not vertically (8.6-8.9 cm: the
target may lead the arm by 3 cm at most, and the surplus is dropped), so z and rotations are commanded at
speeds the arm can follow, where it arrives within 1 mm / 1 mrad.
"""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.robot.controller import rotation_error
from slim_envs.spec import MAX_DELTA_POS, MAX_DELTA_ROT

SETTLE = 15   # control steps after the last command for the arm to arrive


@pytest.fixture(scope="module")
def env():
    e = make("carrot_in_bowl", trial=0, render=False)
    yield e
    e.close()


def action(index: int | None = None, value: float = 0.0, gripper: float = -1.0) -> np.ndarray:
    a = np.zeros(7, np.float32)
    if index is not None:
        a[index] = value
    a[6] = gripper
    return a


def tcp(env):
    pos, mat = env.task.robot.tcp_pose(env.physics)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, mat.ravel())
    return pos, quat


def run(env, command: np.ndarray, steps: int, settle: int = SETTLE):
    """Reset, send ``command`` for ``steps`` steps then zero; the start pose and every pose after a step."""
    env.reset()
    start = tcp(env)
    poses = []
    for k in range(steps + settle):
        env.step(command if k < steps else action(gripper=float(command[6])))
        poses.append(tcp(env))
    return start, poses


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_horizontal_delta_of_1cm_per_step_is_reached(env, axis, sign):
    (p0, q0), poses = run(env, action(axis, sign * 0.01 / MAX_DELTA_POS), 10)
    moved = poses[-1][0] - p0
    assert abs(moved[axis] - sign * 0.10) < 0.006, moved
    assert np.abs(np.delete(moved, axis)).max() < 0.003, moved
    assert np.linalg.norm(rotation_error(poses[-1][1], q0)) < 0.01


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_vertical_delta_is_reached(env, sign):
    (p0, _), poses = run(env, action(2, sign * 0.005 / MAX_DELTA_POS), 20)
    moved = poses[-1][0] - p0
    assert abs(moved[2] - sign * 0.10) < 0.002, moved
    assert np.abs(moved[:2]).max() < 0.002, moved


def test_a_move_does_not_overshoot(env):
    (p0, _), poses = run(env, action(0, 0.5), 8)   # 1 cm per step for 8 cm
    travelled = np.array([p[0] - p0[0] for p, _ in poses])
    assert travelled.max() < 0.08 + 0.002
    assert abs(travelled[-1] - 0.08) < 0.001


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_rotation_delta_is_reached_without_overshoot(env, axis, sign):
    # 0.025 rad per step (0.5 rad/s) for 20 steps: a 0.5 rad turn about a world axis.
    (p0, q0), poses = run(env, action(3 + axis, sign * 0.025 / MAX_DELTA_ROT), 20)
    turned = np.array([rotation_error(q, q0) for _, q in poses])
    assert abs(turned[-1, axis] - sign * 0.5) < 0.01, turned[-1]
    assert np.abs(np.delete(turned[-1], axis)).max() < 0.01, turned[-1]
    assert np.abs(turned[:, axis]).max() < 0.5 * 1.03          # no ringing past the target
    assert np.linalg.norm(poses[-1][0] - p0) < 0.003           # the tool centre stays put


def test_zero_action_holds_the_pose_for_2_seconds(env):
    (p0, q0), poses = run(env, action(), 0, settle=40)
    assert max(np.linalg.norm(p - p0) for p, _ in poses) < 0.002
    assert max(np.linalg.norm(rotation_error(q, q0)) for _, q in poses) < 0.01


# Full-scale commands that drive the arm toward (or into) the ranges of its two limited joints; rolling
# about +x brings joint_3 within 0.05 rad of its upper limit.
LIMIT_PUSHES = [(3, 1.0), (3, -1.0), (1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0), (4, 1.0), (4, -1.0)]


def test_limited_joints_stay_inside_their_ranges(env):
    robot = env.task.robot
    joints = env.physics.bind(robot.arm.joints)
    qpos_ids = np.asarray(joints.qposadr, int)[1:3]            # joint_2, joint_3
    low, high = np.asarray(joints.range)[1:3].T
    closest = np.inf
    for index, value in LIMIT_PUSHES:
        env.reset()
        for _ in range(100):
            env.step(action(index, value))
            q = env.physics.data.ptr.qpos[qpos_ids]
            assert np.all(q >= low) and np.all(q <= high), (index, value, q)
            closest = min(closest, float(np.min(np.minimum(q - low, high - q))))
    assert closest < 0.1, "no push came near a limit: the test no longer exercises the limit handling"


def test_gripper_closes_and_opens(env):
    env.reset()
    closure = lambda ts: float(ts.observation["proprio"][7])
    for _ in range(20):
        ts = env.step(action(gripper=1.0))
    assert closure(ts) > 0.95
    for _ in range(20):
        ts = env.step(action(gripper=-1.0))
    assert closure(ts) < 0.05
    for _ in range(20):
        ts = env.step(action(gripper=0.0))
    assert abs(closure(ts) - 0.5) < 0.05                       # the gripper action is a target closure
