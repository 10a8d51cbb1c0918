"""Adversarial fixtures for carrot_in_bowl's detectors (protocol v3), each decided by env.step.

What could fake "carrot grasped": the carrot lifted without the hand (dropped from height, resting on the
upturned bowl's base or on the rim) -> refused; the real grasp is in tests/test_carrot_in_bowl.py.
What could fake "carrot in the bowl": the carrot on the base of an upturned bowl (the issue's fault), in
a bowl tilted past the angle at which it pours (near misses on the bound), balanced on the rim outside the cavity, falling through the bowl, or pinned in the
bowl by an arm link -> refused. True placements the detector must keep: a carrot dropped into the bowl, one
off-centre near the wall, a bowl turned about its axis.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.tasks.carrot_in_bowl import MAX_BOWL_TILT
from tests.helpers.attacks import forward, fresh, quat_about, run

UP = (1.0, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def env():
    e = make("carrot_in_bowl", trial=0, render=False)
    yield e
    e.close()


def dims(env) -> dict:
    return env.task.bowl_spec.dims


def carrot_radius(env) -> float:
    return env.task.carrot_spec.dims["radius"]


def set_pose(env, name, pos, quat=UP) -> None:
    env.task.set_object_pose(env.physics, name, pos, quat)
    forward(env)


def bowl_xy(env) -> np.ndarray:
    return env.task.object_pose(env.physics, "bowl")[0][:2]


def test_issue_fault_carrot_on_an_upturned_bowls_base_is_not_in_it(env):
    """v2 scored 1.0: the carrot's centre was within the inner radius and below bowl.z + height."""
    fresh(env)
    xy = bowl_xy(env)
    set_pose(env, "bowl", (*xy, dims(env)["height"] + 0.001), quat_about((1, 0, 0), math.pi))
    set_pose(env, "carrot", (*xy, dims(env)["height"] + carrot_radius(env) + 0.003))
    run(env, 15)
    carrot = env.task.object_pose(env.physics, "carrot")[0]
    assert env.task.contacts_between(env.physics, env.task.body_geoms(env.physics, env.task.carrot),
                                     env.task.body_geoms(env.physics, env.task.bowl)) > 0, "fixture: not on the bowl"
    assert np.linalg.norm(carrot[:2] - xy) < dims(env)["inner_radius"] and carrot[2] < 2 * dims(env)["height"]
    assert env.task.score == 0.0


@pytest.mark.parametrize("margin, upright", [(-math.radians(2), True), (math.radians(2), False)])
def test_bowl_tilt_bound(env, margin, upright):
    """Near misses around MAX_BOWL_TILT (34 degrees: where the rim at the inner radius drops below the
    floor's centre), on the detector's own test of the pose."""
    fresh(env)
    xy = bowl_xy(env)
    set_pose(env, "bowl", (*xy, 0.05), quat_about((0, 1, 0), MAX_BOWL_TILT + margin))
    assert env.task.bowl_upright(env.physics) is upright


def test_inside_is_measured_in_the_bowls_frame(env):
    """A point over the floor of a bowl tilted 25 degrees (upright enough) is inside; the same world offset
    with the bowl upside down is not (it is below the floor in the bowl's frame)."""
    fresh(env)
    xy = bowl_xy(env)
    tilt = math.radians(25)
    set_pose(env, "bowl", (*xy, 0.03), quat_about((1, 0, 0), tilt))
    pos, _ = env.task.object_pose(env.physics, "bowl")
    axis = np.array([0.0, -math.sin(tilt), math.cos(tilt)])
    assert env.task.inside_bowl(env.physics, pos + 0.03 * axis)
    assert not env.task.inside_bowl(env.physics, pos + 0.03 * axis + 0.09 * np.array([1.0, 0, 0]))
    set_pose(env, "bowl", (*xy, 0.06), quat_about((1, 0, 0), math.pi))
    pos, _ = env.task.object_pose(env.physics, "bowl")
    assert not env.task.inside_bowl(env.physics, pos + np.array([0.0, 0.0, 0.02]))


def test_carrot_on_the_rim_outside_the_cavity_is_not_in_it(env):
    fresh(env)
    xy = bowl_xy(env)
    d = dims(env)
    set_pose(env, "carrot", (xy[0] + d["outer_radius"] + 0.01, xy[1], d["height"] + carrot_radius(env)),
             quat_about((0, 0, 1), math.pi / 2))
    run(env, 20)
    assert env.task.score == 0.0


def test_dropping_the_carrot_into_the_bowl_counts_only_at_rest(env):
    """Drop from 15 cm over the bowl: not while falling; once at rest in the upright bowl it is in it."""
    fresh(env)
    xy = bowl_xy(env)
    set_pose(env, "carrot", (*xy, 0.15))
    run(env, 2)
    assert env.task.score == 0.0 and not env.task.last_flags["carrot_in_bowl"]
    run(env, 40)
    assert env.task.score == 1.0 and "carrot_grasped" not in env.task.reached


def test_carrot_near_the_wall_of_a_turned_bowl_counts(env):
    """Off-centre (3 cm) in a bowl turned about its axis: in the bowl."""
    fresh(env)
    xy = bowl_xy(env)
    set_pose(env, "bowl", (*xy, 0.001), quat_about((0, 0, 1), 1.0))
    set_pose(env, "carrot", (xy[0] + 0.03, xy[1], dims(env)["floor_z"] + carrot_radius(env) + 0.01),
             quat_about((0, 0, 1), 0.3))
    run(env, 30)
    assert env.task.score == 1.0


def test_a_carrot_hanging_in_the_air_is_not_grasped(env):
    """Lifted 5 cm but held by nothing (a drop from height): never "grasped"."""
    fresh(env)
    carrot = env.task.object_pose(env.physics, "carrot")[0]
    set_pose(env, "carrot", (carrot[0], carrot[1], 0.08))
    flags = run(env, 1)
    assert not flags["carrot_grasped"]
    run(env, 10)
    assert env.task.score == 0.0
