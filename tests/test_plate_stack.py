"""plate_stack milestones on hand-placed states (no expert involved), then the scripted expert."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.experts import ExpertPolicy
from slim_envs.spec import MAX_DELTA_POS
from slim_envs.tasks.layout import place_on_table
from slim_envs.tasks.plate_stack import PLATES, TILT_TOLERANCE, up_axis
from tests.helpers.sim import settle

HOLD = np.array([0, 0, 0, 0, 0, 0, -1], np.float32)   # stand still, hand open
BASE_XY = np.array([0.05, 0.45])
ASIDE_XY = np.array([-0.18, 0.40])
OTHER_XY = np.array([0.20, 0.35])
DROP = 0.001      # hand-placed plates start this far above where they rest, then settle
PINCH_OFFSET_M = 0.013   # the fingers close on a point this far along the tool site's -y axis
GRASP_Z = 0.007          # tool centre above a plate's bottom for the across grasp (as the expert)
LIFT = 0.05
PRESS = 0.001            # lower a held plate this far past its nesting step, so it rests on the one below


@pytest.fixture(scope="module")
def env():
    e = make("plate_stack", trial=0, render=False)
    yield e
    e.close()


def reset(env):
    env.reset()
    return env.task, env.physics


def place_stack(env, names, xy=BASE_XY):
    """Plates ``names`` nested bottom first at ``xy``, each dropped onto its nesting step."""
    task, physics = env.task, env.physics
    step = task.plate_spec.dims["nest_offset"]
    for k, name in enumerate(names):
        place_on_table(physics, task, name, xy, yaw=0.4 * k, z=k * step + (k + 1) * DROP)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)


def test_plates_apart_score_nothing(env):
    reset(env)
    flags = settle(env, 10)
    assert flags == {"two_stacked": False, "three_stacked": False}
    assert env.task.score == 0.0


def test_two_plates_stacked_is_half(env):
    task, physics = reset(env)
    place_stack(env, ["plate_b", "plate_a"])
    place_on_table(physics, task, "plate_c", ASIDE_XY, z=DROP)
    flags = settle(env, 20)
    assert task.nested(physics, "plate_a", "plate_b")
    assert flags["two_stacked"] and not flags["three_stacked"]
    assert task.score == 0.5 and "two_stacked" in task.reached


def test_three_plates_stacked_is_success(env):
    task, physics = reset(env)
    place_stack(env, ["plate_c", "plate_a", "plate_b"])
    flags = settle(env, 20)
    assert flags["three_stacked"] and flags["two_stacked"]
    assert task.score == 1.0 and set(task.reached) == {"two_stacked", "three_stacked"}


@pytest.mark.parametrize("offset", [0.05, 0.07])
def test_plate_leaning_on_another_does_not_count(env, offset):
    """Dropped tilted ``offset`` beside the lower plate's centre, it ends up resting with its underside on
    the lower rim and its far edge on the table: touching, still, but leaning, so not stacked."""
    task, physics = reset(env)
    place_on_table(physics, task, "plate_b", BASE_XY, z=DROP)
    place_on_table(physics, task, "plate_c", ASIDE_XY, z=DROP)
    tilt = np.radians(15.0)
    lean = np.array([np.cos(tilt / 2), 0.0, np.sin(tilt / 2), 0.0])   # about +y: the -x side (over b) rises
    place_on_table(physics, task, "plate_a", BASE_XY + [offset, 0.0], z=0.02, base_quat=lean)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    flags = settle(env, 40)
    _, quat = task.object_pose(physics, "plate_a")
    assert np.arccos(up_axis(quat)[2]) > 2 * TILT_TOLERANCE, "the plate did not stay leaning"
    assert np.linalg.norm(task.object_velocity(physics, "plate_a")[:3]) < 0.01
    assert task.contacts_between(physics, task.body_geoms(physics, task.plates["plate_a"]),
                                 task.body_geoms(physics, task.plates["plate_b"])) > 0
    assert not task.nested(physics, "plate_a", "plate_b")
    assert flags == {"two_stacked": False, "three_stacked": False} and task.score == 0.0


def drive_tcp(env, goal: np.ndarray, gripper: float, steps: int, speed: float = 0.4):
    """Move the tool centre to ``goal`` (orientation held): each action steps the controller's target
    toward it (stepping from the measured pose instead would integrate the arm's lag and overshoot)."""
    task = env.task
    for _ in range(steps):
        delta = np.clip((goal - task.robot.controller.target_pos) / MAX_DELTA_POS, -speed, speed)
        if env.step(np.concatenate([delta, np.zeros(3), [gripper]]).astype(np.float32)).last():
            break
    return task.last_flags


def test_stack_held_by_the_hand_does_not_count(env):
    """The hand picks a plate up, the other is put under it, and the hand sets it down nested but keeps
    holding it: a stack at rest, but held, so it scores nothing until the hand lets go."""
    task, physics = reset(env)
    tcp, rot = task.robot.tcp_pose(physics)
    # The plate's centre under the fingers' pinch point (1.3 cm along the tool's -y axis).
    place_on_table(physics, task, "plate_b", tcp[:2] - PINCH_OFFSET_M * rot[:2, 1], z=DROP)
    place_on_table(physics, task, "plate_a", OTHER_XY, z=DROP)
    place_on_table(physics, task, "plate_c", ASIDE_XY, z=DROP)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    grasp = np.array([tcp[0], tcp[1], GRASP_Z])
    drive_tcp(env, grasp, -1.0, 60)
    drive_tcp(env, grasp, 1.0, 20)
    drive_tcp(env, grasp + [0, 0, LIFT], 1.0, 20)
    held, _ = task.object_pose(physics, "plate_b")
    assert held[2] > 0.8 * LIFT, "the hand did not pick the plate up"
    place_on_table(physics, task, "plate_a", held[:2], z=DROP)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    # Lower the hand until the held plate sits (1 mm into) its nesting step on the one now under it.
    down = task.robot.tcp_pose(physics)[0] - [0, 0, held[2] - task.plate_spec.dims["nest_offset"] + PRESS]
    flags = drive_tcp(env, down, 1.0, 30)
    assert task.held_by_hand(physics, task.plates["plate_b"])
    assert task.nested(physics, "plate_b", "plate_a") and task.on_table(physics, "plate_a")
    assert np.linalg.norm(task.object_velocity(physics, "plate_b")[:3]) < 0.01
    assert not flags["two_stacked"] and task.score == 0.0
    # Let go and move the hand away: the same stack counts.
    drive_tcp(env, down, -1.0, 10)
    drive_tcp(env, down + [0, 0, LIFT], -1.0, 15)
    assert task.nested(physics, "plate_b", "plate_a")
    assert task.score == 0.5 and "two_stacked" in task.reached


def run_expert(trial: int) -> tuple[float, int, int, int]:
    """Score, steps, horizon and tallest final stack of an expert episode (physics only)."""
    env = make("plate_stack", trial=trial, render=False)
    policy = ExpertPolicy()
    ts = env.reset()
    policy.reset(ts.observation["instruction"], seed=trial)
    while not ts.last():
        ts = env.step(policy.act(ts.observation)[0])
    result = (env.task.score, env.task.steps, env.horizon, env.task.tallest_stack(env.physics))
    env.close()
    return result


def test_expert_stacks_all_three():
    score, steps, horizon, tallest = run_expert(0)
    assert score == 1.0 and tallest == len(PLATES)
    assert steps < 0.75 * horizon, "the horizon should stay well above the expert's episode length"


@pytest.mark.slow
@pytest.mark.parametrize("trial", range(1, 6))
def test_expert_stacks_all_three_more_trials(trial):
    score, steps, horizon, _ = run_expert(trial)
    assert score == 1.0 and steps < horizon
