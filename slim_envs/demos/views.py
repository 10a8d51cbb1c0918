"""Rendering the protocol's two views from stored states, and finding bodies that pass through each other.

Setting a state and running mj_forward gives the same kinematics as the episode had when the frame was
taken, so rendering from ``states`` reproduces the recorded frames exactly (checked by the tests).
"""
from __future__ import annotations

import mujoco
import numpy as np

from slim_envs.arena import WORKSPACE_CAMERA
from slim_envs.demos import layout
from slim_envs.demos.record import get_state


def set_state(env, state: np.ndarray) -> None:
    model, data = env.physics.model.ptr, env.physics.data.ptr
    mujoco.mj_setState(model, data, np.asarray(state, np.float64), layout.state_spec())
    mujoco.mj_forward(model, data)


def render_views(env) -> dict[str, np.ndarray]:
    return {"workspace_rgb": env.render_camera(WORKSPACE_CAMERA),
            "wrist_rgb": env.render_camera(env.task.robot.wrist_camera)}


def seeded_base_state(env, candidate: int) -> np.ndarray:
    """The state of the candidate's seeded reset: in it the condition has placed its own bodies."""
    env.set_trial(candidate)
    env.reset()
    return get_state(env.physics)


class OverlapCounter:
    """Counts contacts between bodies only the target model has (e.g. distractors) and the task's bodies
    (robot and task objects; the world body and the table, which distractors rest on, are excluded)."""

    def __init__(self, env, extra_body_names: set[str]):
        model = env.physics.model.ptr
        extra = np.array([mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) in extra_body_names
                          for b in range(model.nbody)])
        self._extra_geom = extra[model.geom_bodyid]
        self._ignored_geom = model.geom_bodyid == 0
        self._ignored_geom[np.asarray(env.task.table_geoms(env.physics), int)] = True

    def overlapping(self, env) -> bool:
        data = env.physics.data.ptr
        n = data.ncon
        if n == 0 or not self._extra_geom.any():
            return False
        g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
        e1, e2 = self._extra_geom[g1], self._extra_geom[g2]
        task1 = ~e1 & ~self._ignored_geom[g1]
        task2 = ~e2 & ~self._ignored_geom[g2]
        return bool(np.any((e1 & task2) | (e2 & task1)))


def body_names(model: mujoco.MjModel) -> set[str]:
    return {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(model.nbody)}
