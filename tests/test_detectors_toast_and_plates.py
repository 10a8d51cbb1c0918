"""Adversarial fixtures for toast_to_plate's and plate_stack's detectors (protocol v3), each decided by
env.step (the hand-held cases are in tests/test_toast_to_plate.py and tests/test_plate_stack.py).

toast_to_plate. "Toast grasped" could be faked by a slice lifted out without the hand (dropped from height)
-> refused; its "out of the slot" must hold along a tilted toaster's own axis (v2 used the world height of
an upright toaster's top: a slice pulled out of a toaster lying on its side was never out). "Toast on the
plate" could be faked by a slice falling through the plate's pose or one pinned by an arm link (leaning on the
table: tests/test_toast_to_plate.py) -> refused; a slice dropped onto the plate that comes to rest there counts.

plate_stack. "Stacked" could be faked by a plate resting on an upturned plate, a stack pinned by an arm link
(not released), or plates falling through the nested pose -> refused; a plate set nested at any yaw counts.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.tasks.layout import place_on_table
from tests.helpers.attacks import (arm_base_surface, clear_pushes, forward, fresh, push, quat_about, quat_mul, run,
                                   touches_arm_link)

LYING_FLAT = quat_about((1, 0, 0), math.pi / 2)     # the slice's faces up


@pytest.fixture(scope="module")
def toast_env():
    e = make("toast_to_plate", trial=0, render=False)
    yield e
    e.close()


@pytest.fixture(scope="module")
def plate_env():
    e = make("plate_stack", trial=0, render=False)
    yield e
    e.close()


# ----------------------------------------------------------------- toast_to_plate
def test_a_slice_dropped_from_above_the_toaster_is_not_grasped(toast_env):
    task, physics = fresh(toast_env)
    toaster = task.object_pose(physics, "toaster")[0]
    toast = task.object_pose(physics, "toast")
    task.set_object_pose(physics, "toast", (toaster[0], toaster[1] + 0.12, 0.35), toast[1])
    forward(toast_env)
    flags = run(toast_env, 1)
    assert task.out_of_slot(physics) and not flags["toast_grasped"]
    run(toast_env, 5)
    assert task.score == 0.0


def test_out_of_the_slot_follows_the_toasters_tilt(toast_env):
    """The toaster lying on its side: a slice 3 cm beyond the slot's mouth along the toaster's axis is out
    (v2: its lowest point was below the upright top height, never out); the slice in the slot is not."""
    task, physics = fresh(toast_env)
    height = task.toaster_spec.dims["height"]
    width = task.toaster_spec.dims["width"]
    toaster = task.object_pose(physics, "toaster")[0]
    side = quat_about((1, 0, 0), math.pi / 2)            # toaster +z now points along world -y
    task.set_object_pose(physics, "toaster", (toaster[0], toaster[1], width / 2 + 0.001), side)
    forward(toast_env)
    _, toaster_quat = task.object_pose(physics, "toaster")
    pos = task.object_pose(physics, "toaster")[0]
    axis = np.array([0.0, -1.0, 0.0])
    floor = task.toaster_spec.sites["slot_floor"][2]
    in_slot = pos + axis * (floor + task.toast_spec.dims["height"] / 2 + 0.001)
    task.set_object_pose(physics, "toast", in_slot, toaster_quat)
    forward(toast_env)
    assert not task.out_of_slot(physics)
    out = pos + axis * (height + task.toast_spec.dims["height"] / 2 + 0.03)
    task.set_object_pose(physics, "toast", out, toaster_quat)
    forward(toast_env)
    assert task.out_of_slot(physics)
    assert task.toast_lowest_z(physics) < pos[2] + height, "fixture: v2's rule would call it in the slot"
    assert task.toaster_top_z(physics) == pytest.approx(pos[2] + width / 2, abs=0.003)


def test_out_of_the_slot_of_an_upright_toaster_is_the_old_rule(toast_env):
    task, physics = fresh(toast_env)
    toaster, quat = task.object_pose(physics, "toaster")
    for dz, out in ((0.003, True), (-0.003, False)):
        z = toaster[2] + task.toaster_spec.dims["height"] + task.toast_spec.dims["height"] / 2 + dz
        task.set_object_pose(physics, "toast", (toaster[0], toaster[1], z), quat)
        forward(toast_env)
        assert task.out_of_slot(physics) is out
        assert task.toaster_top_z(physics) == pytest.approx(toaster[2] + task.toaster_spec.dims["height"], abs=1e-9)


def test_a_slice_dropped_onto_the_plate_counts_only_at_rest(toast_env):
    task, physics = fresh(toast_env)
    plate = task.object_pose(physics, "plate")[0]
    task.set_object_pose(physics, "toast", (plate[0], plate[1], 0.12), LYING_FLAT)
    forward(toast_env)
    flags = run(toast_env, 2)
    assert not flags["toast_on_plate"] and task.score == 0.0
    run(toast_env, 40)
    assert task.score == 1.0 and "toast_grasped" not in task.reached


def test_a_slice_on_the_plate_pinned_by_an_arm_link_is_not_released(toast_env):
    """The plate against the arm's base link and the slice lying on it pushed against the link: touching the
    robot (not the hand), so not on the plate alone; 2 cm off the arm it is."""
    task, physics = fresh(toast_env)
    direction = np.array([1.0, 1.0]) / np.sqrt(2)
    plate_h = task.plate_spec.dims["height"]
    zs = np.linspace(plate_h, plate_h + task.toast_spec.dims["thickness"], 4)
    half = task.toast_spec.dims["width"] / 2
    reach = max(arm_base_surface(toast_env, z, direction) for z in zs) + half
    yaw = math.atan2(direction[1], direction[0])
    for gap, pinned in ((-0.0005, True), (0.02, False)):
        task, physics = fresh(toast_env)
        place_on_table(physics, task, "plate", direction * (reach + 0.01 + gap))
        place_on_table(physics, task, "toast", direction * (reach + gap), yaw=yaw,
                       z=plate_h + task.toast_spec.dims["thickness"] / 2 + 0.002, base_quat=LYING_FLAT)
        forward(toast_env)
        if pinned:
            push(toast_env, "toast", -0.1 * np.r_[direction, 0.0])
        try:
            flags = run(toast_env, 20)
            assert touches_arm_link(toast_env, "toast") is pinned, "fixture: the slice's contact with the arm"
            assert bool(flags["toast_on_plate"]) is not pinned
        finally:
            clear_pushes(toast_env)


# ----------------------------------------------------------------- plate_stack
def nest(env, names, xy, yaw_step=0.4):
    task, physics = env.task, env.physics
    step = task.plate_spec.dims["nest_offset"]
    for k, name in enumerate(names):
        place_on_table(physics, task, name, xy, yaw=yaw_step * k, z=k * step + (k + 1) * 0.001)
    forward(env)


def test_a_plate_on_an_upturned_plate_is_not_stacked(plate_env):
    task, physics = fresh(plate_env)
    xy = np.array([0.05, 0.45])
    height = task.plate_spec.dims["height"]
    task.set_object_pose(physics, "plate_b", (*xy, height + 0.001), quat_about((1, 0, 0), math.pi))
    place_on_table(physics, task, "plate_a", xy, z=height + 0.004)
    place_on_table(physics, task, "plate_c", (-0.18, 0.40), z=0.001)
    forward(plate_env)
    run(plate_env, 20)
    assert task.score == 0.0


def test_a_plate_falling_through_the_nested_pose_does_not_count_before_rest(plate_env):
    task, physics = fresh(plate_env)
    xy = np.array([0.05, 0.45])
    place_on_table(physics, task, "plate_b", xy, z=0.001)
    place_on_table(physics, task, "plate_a", xy, z=0.10)
    place_on_table(physics, task, "plate_c", (-0.18, 0.40), z=0.001)
    forward(plate_env)
    flags = run(plate_env, 2)
    assert not flags["two_stacked"]
    run(plate_env, 40)
    assert task.score == 0.5     # dropped centred from 10 cm it settles nested: a placement


@pytest.mark.parametrize("yaw_step", [0.0, 2.5])
def test_nested_plates_count_at_any_yaw(plate_env, yaw_step):
    task, physics = fresh(plate_env)
    nest(plate_env, ["plate_c", "plate_a", "plate_b"], np.array([0.05, 0.45]), yaw_step)
    run(plate_env, 30)
    assert task.score == 1.0


def test_a_stack_pinned_by_an_arm_link_is_not_released(plate_env):
    """Two nested plates pushed against the arm's base link: released from the hand but not from the robot,
    so not a stack; the same two plates 2 cm off the arm are."""
    task, physics = fresh(plate_env)
    direction = np.array([1.0, 1.0]) / np.sqrt(2)
    radius = task.plate_spec.dims["radius"]
    zs = np.linspace(0.002, task.plate_spec.dims["height"] + task.plate_spec.dims["nest_offset"], 6)
    reach = max(arm_base_surface(plate_env, z, direction) for z in zs) + radius
    place_on_table(physics, task, "plate_c", (-0.18, 0.40), z=0.001)
    nest(plate_env, ["plate_a", "plate_b"], direction * (reach - 0.0005))
    for name in ("plate_a", "plate_b"):
        push(plate_env, name, -0.2 * np.r_[direction, 0.0])
    try:
        flags = run(plate_env, 20)
        assert any(touches_arm_link(plate_env, n) for n in ("plate_a", "plate_b")), "fixture: not touching the arm"
        assert not flags["two_stacked"] and task.score == 0.0
    finally:
        clear_pushes(plate_env)
    task, physics = fresh(plate_env)
    place_on_table(physics, task, "plate_c", (-0.18, 0.40), z=0.001)
    nest(plate_env, ["plate_a", "plate_b"], direction * (reach + 0.02))
    run(plate_env, 20)
    assert task.score == 0.5
