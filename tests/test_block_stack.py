"""block_stack layout and milestones on hand-placed states (no expert involved)."""
from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.experts.block_stack import GRASP_DZ, PINCH_OFFSET, PRECLOSE
from slim_envs.spec import MAX_DELTA_POS
from slim_envs.tasks.block_stack import BLOCK_SIZE, COLORS, MIN_SEPARATION, REGION_HIGH, REGION_LOW
from slim_envs.tasks.layout import place_on_table

OPEN, CLOSED = -1.0, 1.0
FAR_AWAY = {"red": (-0.25, 0.62), "green": (0.0, 0.64), "blue": (0.25, 0.62)}   # out of the hand's way


@pytest.fixture()
def env():
    e = make("block_stack", trial=0, render=False)
    e.reset()
    yield e
    e.close()


def hold(env, steps: int, gripper: float = OPEN, tcp_target=None):
    """Step ``steps`` control steps (or until the episode ends) with the hand still, or driven toward
    ``tcp_target``; returns the last step's flags."""
    for _ in range(steps):
        move = np.zeros(3)
        if tcp_target is not None:   # move the controller's target pose (not the lagging measured pose) there
            move = np.clip((np.asarray(tcp_target) - env.task.robot.controller.target_pos) / MAX_DELTA_POS, -1, 1)
        if env.step(np.r_[move, np.zeros(3), gripper].astype(np.float32)).last():
            break
    return env.task.last_flags


def rest_z(env) -> float:
    return env.task.scene.rest_height(env.physics, env.task.blocks["blue"])


def put(env, color: str, xy, level: int = 0, yaw: float = 0.0) -> None:
    """Put a block upright at ``xy``, ``level`` blocks up (0 = on the table), 1 mm above its support."""
    place_on_table(env.physics, env.task, color, xy, yaw=yaw, z=rest_z(env) + level * (BLOCK_SIZE + 0.001))
    mujoco.mj_forward(env.physics.model.ptr, env.physics.data.ptr)


def put_tilted(env, color: str, pos, tilt: float) -> None:
    """A block at ``pos`` rotated by ``tilt`` about world y (a block leaning on an edge)."""
    about_y = (np.cos(tilt / 2), 0.0, np.sin(tilt / 2), 0.0)
    place_on_table(env.physics, env.task, color, pos[:2], z=pos[2], base_quat=about_y)
    mujoco.mj_forward(env.physics.model.ptr, env.physics.data.ptr)


def pos_of(env, color: str) -> np.ndarray:
    return env.task.object_pose(env.physics, color)[0]


def test_layout_is_separated_upright_and_paired_across_conditions(env):
    points = [pos_of(env, c) for c in COLORS]
    for a, b in itertools.combinations(points, 2):
        assert np.linalg.norm(a[:2] - b[:2]) >= MIN_SEPARATION
    for p in points:
        assert np.all(p[:2] >= REGION_LOW) and np.all(p[:2] <= REGION_HIGH)
        assert p[2] == pytest.approx(rest_z(env))
    other = make("block_stack", "lighting", trial=0, render=False)
    other.reset()
    assert other.episode.layout_digest == env.episode.layout_digest
    other.set_trial(1)
    other.reset()
    assert other.episode.layout_digest != env.episode.layout_digest
    other.close()


def test_blocks_apart_on_the_table_score_nothing(env):
    assert hold(env, 10) == {"red_on_blue": False, "stack_complete": False}
    assert env.task.score == 0.0


def test_red_resting_on_blue_is_the_first_milestone(env):
    blue = pos_of(env, "blue")
    put(env, "red", blue[:2] + np.array([0.006, -0.004]), level=1, yaw=0.4)   # a little off-centre and turned
    flags = hold(env, 15)
    assert flags["red_on_blue"] and not flags["stack_complete"]
    assert env.task.score == 0.5 and "red_on_blue" in env.task.reached


def test_the_order_matters(env):
    """Green on blue is a stack of two, but not the instructed one."""
    put(env, "green", pos_of(env, "blue")[:2], level=1)
    assert not hold(env, 15)["red_on_blue"]
    assert env.task.score == 0.0


def test_red_beside_blue_is_not_stacked(env):
    blue = pos_of(env, "blue")
    put(env, "red", blue[:2] + np.array([BLOCK_SIZE + 0.001, 0.0]))       # face to face on the table
    assert not hold(env, 15)["red_on_blue"]
    assert env.task.score == 0.0


def test_red_leaning_on_blue_is_not_stacked(env):
    """One bottom edge on the table, tipped toward blue until it leans on blue's side face."""
    blue = pos_of(env, "blue")
    tilt = np.deg2rad(30.0)
    half = BLOCK_SIZE / 2
    reach = half * (np.cos(tilt) + np.sin(tilt))          # centre to lowest corner (and to the far edge)
    # Tipped about -y: its lowest edge is on the far side from blue and its centre of mass beyond that edge,
    # so it falls onto blue.
    put_tilted(env, "red", (blue[0] - half - reach - 0.002, blue[1], reach + 0.001), -tilt)
    flags = hold(env, 20)
    red = pos_of(env, "red")
    assert env.task.contacts_between(env.physics, env.task.body_geoms(env.physics, env.task.blocks["red"]),
                                     env.task.body_geoms(env.physics, env.task.blocks["blue"])) > 0, "not leaning"
    assert red[2] < rest_z(env) + BLOCK_SIZE / 2
    assert not flags["red_on_blue"] and env.task.score == 0.0


def test_red_hanging_over_blues_edge_is_not_stacked(env):
    """Red put on blue with its centre of mass past blue's edge tips off: never stacked."""
    blue = pos_of(env, "blue")
    put(env, "red", blue[:2] + np.array([BLOCK_SIZE / 2 + 0.004, 0.0]), level=1)
    flags = hold(env, 30)
    assert pos_of(env, "red")[2] < blue[2] + BLOCK_SIZE - 0.003, "red stayed on blue past its tipping edge"
    assert not flags["red_on_blue"] and env.task.score == 0.0


def test_three_stacked_is_success_and_ends_the_episode(env):
    xy = pos_of(env, "blue")[:2]
    put(env, "red", xy, level=1, yaw=0.2)
    put(env, "green", xy + np.array([-0.003, 0.005]), level=2, yaw=-0.3)
    for _ in range(30):
        ts = env.step(np.array([0, 0, 0, 0, 0, 0, OPEN], np.float32))
        if ts.last():
            break
    assert ts.last() and ts.discount == 0.0
    assert env.task.score == 1.0
    assert set(env.task.reached) == {"red_on_blue", "stack_complete"}


def test_a_stack_still_held_by_the_hand_is_not_released(env):
    """Green pinched in the hand and lowered onto red on blue: not complete until the hand lets go."""
    task, physics = env.task, env.physics
    model = physics.model.ptr
    for color, xy in FAR_AWAY.items():
        put(env, color, xy)
    lift = 0.01                                             # green starts this far above its place on red
    green_z = rest_z(env) + 2 * (BLOCK_SIZE + 0.001)
    tcp, _ = task.robot.tcp_pose(physics)
    grasp = np.array([tcp[0], tcp[1], green_z + lift + GRASP_DZ])   # the expert's pinch height on a block
    hold(env, 40, OPEN, tcp_target=grasp)
    tcp, rot = task.robot.tcp_pose(physics)
    assert np.linalg.norm(tcp - grasp) < 0.005, "the arm did not get to the grasp pose"
    pinch_xy = (tcp + PINCH_OFFSET * rot[:, 1])[:2]       # where the fingers meet
    put(env, "blue", pinch_xy)
    put(env, "red", pinch_xy, level=1)
    place_on_table(physics, task, "green", pinch_xy, z=green_z + lift)
    mujoco.mj_forward(model, physics.data.ptr)
    # Close on green (in two stages, as the expert) with gravity off (it would fall before the fingers
    # arrive), then let it hang.
    gravity = model.opt.gravity.copy()
    model.opt.gravity[:] = 0
    hold(env, 8, PRECLOSE, tcp_target=grasp)
    hold(env, 15, CLOSED, tcp_target=grasp)
    model.opt.gravity[:] = gravity
    hold(env, 5, CLOSED, tcp_target=grasp)
    assert task.held_by_hand(physics, task.blocks["green"])
    # Lower it until it sits on red, still holding it (pressing further would sink it into red).
    gap = pos_of(env, "green")[2] - pos_of(env, "red")[2] - BLOCK_SIZE
    tcp, _ = task.robot.tcp_pose(physics)
    flags = hold(env, 20, CLOSED, tcp_target=tcp - np.array([0.0, 0.0, max(gap, 0.0) + 0.0005]))
    assert task.held_by_hand(physics, task.blocks["green"])
    assert task.rests_on(physics, "green", "red") and flags["red_on_blue"]
    assert not flags["stack_complete"] and task.score == 0.5
    # Let go: now the same stack counts (and the episode ends).
    hold(env, 20, OPEN)
    assert task.score == 1.0 and "stack_complete" in task.reached
