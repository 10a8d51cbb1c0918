"""Adversarial fixtures for wipe_board's detectors (protocol v3), each decided by env.step.

What could fake "board wiped" and the fixture that tries it:
- the eraser on its side (or on end, or upside down) swept over the board while pressed: the issue's fault
  (v2 erased 74-100 %); the felt does not face the board -> nothing erased;
- the eraser pushed flat over the whole face under its own weight only (push without grasp, no press)
  -> nothing erased (v2 scored 1.0 so);
- a press just under the force bound -> nothing; just over -> erases;
- dropping the eraser flat onto the marks from height -> at most the footprint, far from the milestone.
What could fake "eraser grasped": the eraser floating above the board without the hand -> refused (the real
grasp is in tests/test_wipe_board.py).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.tasks.wipe_board import MIN_WIPE_WEIGHTS
from tests.helpers.attacks import STILL, forward, fresh, push, quat_about, quat_mul, run


@pytest.fixture(scope="module")
def env():
    e = make("wipe_board", trial=0, render=False)
    yield e
    e.close()


def board(env):
    """(origin, rotation, face height, yaw) of the whiteboard."""
    import mujoco
    pos, quat = env.task.object_pose(env.physics, "whiteboard")
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, quat)
    rot = rot.reshape(3, 3)
    return pos, rot, pos[2] + env.task.board_spec.dims["surface_z"], float(np.arctan2(rot[1, 0], rot[0, 0]))


def weight(env) -> float:
    return env.task.min_wipe_force(env.physics) / MIN_WIPE_WEIGHTS


def sweep(env, quat_local, lift: float, press: float, rows=5, max_steps: int = 100) -> None:
    """Sweep the eraser, in orientation ``quat_local`` (relative to the board frame), along ``rows`` rows
    covering the writing face, its origin ``lift`` above the face, pushed down with ``press`` newtons and
    driven along each row by setting its velocity (a hand pushing it, no grasp)."""
    task, physics = env.task, env.physics
    origin, rot, surface, yaw = board(env)
    quat = quat_mul(quat_about((0, 0, 1), yaw), quat_local)
    half = np.asarray(task.board_spec.dims["face_half"])
    dof = task.object_addresses("eraser")[1]
    qvel = physics.data.ptr.qvel
    for y in np.linspace(-half[1] + 0.02, half[1] - 0.02, rows):
        start = origin + rot[:, :2] @ np.array([-half[0], y])
        task.set_object_pose(physics, "eraser", (start[0], start[1], surface + lift), quat)
        forward(env)
        push(env, "eraser", (0.0, 0.0, -press))
        for _ in range(max_steps):
            here = task.object_pose(physics, "eraser")[0]
            local = (here - origin) @ rot[:, :2]
            if local[0] > half[0]:
                break
            qvel[dof:dof + 3] = np.r_[rot[:2, 0] * 0.2, 0.0]
            qvel[dof + 3:dof + 6] = 0.0
            if env.step(STILL).last():
                return
    push(env, "eraser", (0.0, 0.0, 0.0))


FLAT = (1.0, 0.0, 0.0, 0.0)
ON_SIDE = quat_about((1, 0, 0), math.pi / 2)       # lying on a long side face
ON_END = quat_about((0, 1, 0), math.pi / 2)        # standing on a short end face
UPSIDE_DOWN = quat_about((1, 0, 0), math.pi)       # handle on the board, felt up


@pytest.mark.parametrize("name, quat, lift", [
    ("on its side (the issue's fault)", ON_SIDE, 0.0255),
    ("on end", ON_END, 0.0505),
    ("upside down", UPSIDE_DOWN, 0.0305),
])
def test_a_felt_not_facing_the_board_erases_nothing(env, name, quat, lift):
    fresh(env)
    sweep(env, quat, lift, press=3 * weight(env) * MIN_WIPE_WEIGHTS)
    assert env.task.erased_fraction == 0.0, name
    assert env.task.score == 0.0


def test_pushing_the_eraser_flat_under_its_own_weight_erases_nothing(env):
    """Push without grasp and without pressing: the felt touches every mark but does not wipe."""
    fresh(env)
    sweep(env, FLAT, 0.0005, press=0.0)
    assert env.task.felt_on_board(env.physics) or env.task.erased_fraction == 0.0
    assert env.task.erased_fraction == 0.0 and env.task.score == 0.0


@pytest.mark.parametrize("weights, erases", [(MIN_WIPE_WEIGHTS - 1.0, False), (MIN_WIPE_WEIGHTS + 1.5, True)])
def test_press_force_bound(env, weights, erases):
    """Near misses around MIN_WIPE_WEIGHTS: the eraser's weight plus a push makes the felt's load."""
    fresh(env)
    sweep(env, FLAT, 0.0005, press=(weights - 1.0) * weight(env), rows=2)
    assert (env.task.erased_fraction > 0.0) is erases


def test_pressed_flat_sweeps_wipe_the_board(env):
    """The true positive beside the attacks: pressed and facing the board, the same sweeps wipe it."""
    fresh(env)
    sweep(env, FLAT, 0.0005, press=3.0)
    assert env.task.score == 1.0 and "eraser_grasped" not in env.task.reached


@pytest.mark.parametrize("tilt, faces", [(math.radians(44), True), (math.radians(46), False),
                                          (math.radians(10), True), (math.radians(90), False)])
def test_facing_bound(env, tilt, faces):
    """The felt faces the board while its normal is nearer the board's than any side's (45 degrees for a
    tilt about one axis), on the detector's own test."""
    import mujoco
    fresh(env)
    _, _, surface, yaw = board(env)
    quat = quat_mul(quat_about((0, 0, 1), yaw), quat_about((1, 0, 0), tilt))
    pos = env.task.object_pose(env.physics, "eraser")[0]
    env.task.set_object_pose(env.physics, "eraser", (pos[0], pos[1], surface + 0.05), quat)
    forward(env)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, env.task.object_pose(env.physics, "eraser")[1])
    assert env.task.felt_faces_board(env.physics, rot.reshape(3, 3)) is faces


def test_dropping_the_eraser_on_the_marks_erases_at_most_its_footprint(env):
    """Drop flat from 3 cm onto the marked region's centre and leave it: the impact may stamp the cells
    under the felt (a press), never more, and the board is not wiped."""
    task, physics = fresh(env)
    marks = physics.data.ptr.geom_xpos[task._cell_geoms[task._marked]]
    centre = marks.mean(axis=0)
    _, _, surface, yaw = board(env)
    task.set_object_pose(physics, "eraser", (centre[0], centre[1], surface + 0.03), quat_about((0, 0, 1), yaw))
    forward(env)
    run(env, 20)
    felt = np.asarray(task.eraser_spec.dims["felt_half"])
    erased = physics.data.ptr.geom_xpos[task._cell_geoms[task._erased]]
    if len(erased):
        import mujoco
        pos, quat = task.object_pose(physics, "eraser")
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        local = (erased - pos) @ rot.reshape(3, 3)
        assert np.all(np.abs(local[:, :2]) <= felt + 0.01), "erased a cell outside the felt's footprint"
    assert task.score == 0.0 and task.erased_fraction < 0.9


def test_an_eraser_floating_above_the_board_is_not_grasped(env):
    task, physics = fresh(env)
    model = physics.model.ptr
    gravity = model.opt.gravity.copy()
    model.opt.gravity[:] = 0
    try:
        _, _, surface, yaw = board(env)
        pos = task.object_pose(physics, "eraser")[0]
        task.set_object_pose(physics, "eraser", (pos[0], pos[1], surface + 0.05), quat_about((0, 0, 1), yaw))
        forward(env)
        flags = run(env, 5)
    finally:
        model.opt.gravity[:] = gravity
    assert not flags["eraser_grasped"] and task.score == 0.0
