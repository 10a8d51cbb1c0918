"""Helpers of the adversarial detector suite (tests/test_detectors_*.py): hand-set states written through
the tasks' public hooks (``set_object_pose``, ``place_on_table``, velocities, external pushes), after which
the environment's own ``step`` with zero motion decides the flags."""
from __future__ import annotations

import mujoco
import numpy as np

from slim_envs.evaluation.trace import EpisodeTrace

STILL = np.array([0, 0, 0, 0, 0, 0, -1], np.float32)    # the arm holds its pose, hand open


def quat_about(axis, angle: float) -> np.ndarray:
    """(w, x, y, z) of a rotation by ``angle`` about ``axis``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


def quat_mul(a, b) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def forward(env) -> None:
    mujoco.mj_forward(env.physics.model.ptr, env.physics.data.ptr)


def fresh(env, trial: int = 0):
    """Reset ``env`` (built once per module) to ``trial``; returns (task, physics)."""
    env.set_trial(trial)
    env.reset()
    return env.task, env.physics


def run(env, steps: int, action=STILL, trace: EpisodeTrace | None = None) -> dict:
    """Step ``steps`` control steps (or until the episode ends); the flags of the last step."""
    for _ in range(steps):
        ts = env.step(action)
        if trace is not None:
            trace.observe(action)
        if ts.last():
            break
    return env.task.last_flags


def push(env, name: str, force) -> None:
    """A constant external force (N, world frame) on a task object's body until the next call (zeros stop it)."""
    body = env.task.scene.body_id(env.physics, env.task.scene.task_objects[name])
    env.physics.data.ptr.xfrc_applied[body] = (*np.asarray(force, float), 0.0, 0.0, 0.0)


def clear_pushes(env) -> None:
    env.physics.data.ptr.xfrc_applied[:] = 0.0


def arm_base_surface(env, z: float, toward=(0.0, 1.0)) -> float:
    """Distance from the arm's base axis (world origin) to the surface of the arm's own link geoms (not the
    hand) at height ``z`` along the horizontal direction ``toward``: where an object standing there would
    touch an arm link."""
    task, physics = env.task, env.physics
    model, data = physics.model.ptr, physics.data.ptr
    direction = np.r_[np.asarray(toward, float) / np.linalg.norm(toward), 0.0]
    start = direction * 0.5 + np.array([0.0, 0.0, z])
    hand = set(task.robot.hand_geom_ids(physics).tolist())
    arm = [g for g in task.robot.robot_geom_ids(physics).tolist() if g not in hand]
    best = np.inf
    for g in arm:
        # One geom at a time: ray against a single geom's group would also hit the table and the objects.
        dist = mujoco.mj_rayMesh(model, data, g, start, -direction) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH \
            else mujoco.mju_rayGeom(data.geom_xpos[g], data.geom_xmat[g], model.geom_size[g], start, -direction,
                                   model.geom_type[g])
        if dist >= 0:
            best = min(best, 0.5 - dist)
    return float(best)


def touches_arm_link(env, name: str) -> bool:
    """The object touches a robot geom that is not part of the hand."""
    task, physics = env.task, env.physics
    hand = task.robot.hand_geom_ids(physics)
    arm = np.setdiff1d(task.robot.robot_geom_ids(physics), hand)
    return task.contacts_between(physics, task.body_geoms(physics, task.scene.task_objects[name]), arm) > 0
