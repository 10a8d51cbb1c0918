"""Adversarial fixtures for block_stack's detectors (protocol v3): states that fake a milestone (false
positives) and true stacks the old detector refused (false negatives), each decided by env.step.

What could fake "red on blue" / "stack complete", and the fixture that tries it:
- the right blocks stacked in the wrong order (green / blue / red: red on blue, blue on green) -> refused;
- a block hanging past its tipping edge (centre of mass outside the support) -> it falls, refused;
- a top block whose own offset is fine but whose joint centre of mass with the middle one overhangs;
- a stack pinned by an arm link (not the hand) -> not released;
- a block dropped from height (a real place if it ends stable) and a block knocked off after the milestone
  (the score stays latched; the trace labels it ``undid_milestone``).
"""
from __future__ import annotations

import numpy as np
import pytest

from slim_envs.env import make
from slim_envs.evaluation.trace import EpisodeTrace
from slim_envs.tasks.block_stack import BLOCK_SIZE
from slim_envs.tasks.layout import place_on_table
from tests.helpers.attacks import arm_base_surface, clear_pushes, forward, fresh, push, run, touches_arm_link

FAR = {"red": (-0.25, 0.62), "green": (0.0, 0.64), "blue": (0.25, 0.62)}
HALF = BLOCK_SIZE / 2


@pytest.fixture(scope="module")
def env():
    e = make("block_stack", trial=0, render=False)
    yield e
    e.close()


def put(env, color: str, xy, level: int = 0, yaw: float = 0.0) -> None:
    """A block upright at ``xy`` (level 0 on the table), 1 mm above its support, at rest."""
    task = env.task
    z = task.scene.rest_height(env.physics, task.blocks[color]) + level * (BLOCK_SIZE + 0.001)
    place_on_table(env.physics, task, color, xy, yaw=yaw, z=z)
    forward(env)


def pos(env, color: str) -> np.ndarray:
    return env.task.object_pose(env.physics, color)[0]


def stack(env, offsets, yaws=(0.0, 0.0, 0.0), order=("blue", "red", "green"), base_xy=None) -> None:
    """``order`` bottom to top at ``base_xy`` (default: blue's layout spot), level k shifted by the sum of the
    first k ``offsets`` (xy) from the bottom block."""
    base = np.asarray(base_xy if base_xy is not None else pos(env, "blue")[:2], float)
    for color in env.task.blocks:            # everything out of the way first
        put(env, color, FAR[color])
    shift = np.zeros(2)
    for level, (color, yaw) in enumerate(zip(order, yaws)):
        if level:
            shift = shift + np.asarray(offsets[level - 1], float)
        put(env, color, base + shift, level, yaw)


# ----------------------------------------------------------------- the issue's two block_stack faults
@pytest.mark.parametrize("trial", [0, 1])
def test_issue_fault_a_stable_off_centre_stack_counts(env, trial):
    """v2 refused it (CENTER_TOLERANCE = size / 3 = 1.5 cm): red 1.76 cm off blue's centre (stable up to
    2.25 cm: half an edge), green centred on red, released, right order."""
    fresh(env, trial)
    stack(env, [(0.0176, 0.0), (0.0, 0.0)])
    run(env, 30)
    assert env.task.score == 1.0 and set(env.task.reached) == {"red_on_blue", "stack_complete"}


def test_issue_fault_wrong_order_tower_earns_nothing(env):
    """Green on the table, blue on green, red on blue: red rests on blue, but blue is not on the table."""
    fresh(env)
    stack(env, [(0.0, 0.0), (0.0, 0.0)], order=("green", "blue", "red"))
    flags = run(env, 30)
    assert env.task.rests_on(env.physics, "red", "blue"), "fixture: red does rest on blue"
    assert not flags["red_on_blue"] and env.task.score == 0.0


# ----------------------------------------------------------------- near misses around the tipping bound
@pytest.mark.parametrize("offset, stays", [(HALF - 0.003, True), (HALF + 0.003, False)])
def test_red_on_blue_around_the_tipping_edge(env, offset, stays):
    """Two aligned cubes: the bound is half an edge (2.25 cm). 3 mm inside it red stays and counts; 3 mm
    past it red tips off and never counts."""
    fresh(env)
    for color in ("red", "green", "blue"):
        put(env, color, FAR[color])
    blue = pos(env, "blue")
    put(env, "red", blue[:2] + (offset, 0.0), level=1)
    run(env, 30)
    on_blue = bool(pos(env, "red")[2] > blue[2] + BLOCK_SIZE - 0.003)
    assert on_blue is stays
    assert (env.task.score == 0.5) is stays


def test_rotated_red_is_judged_on_the_overlap_of_the_faces(env):
    """Red turned 45 degrees on blue: the support is the octagon where the two squares overlap. Red 1.7 cm
    off along blue's diagonal (over v2's 1.5 cm round tolerance) is 1 cm inside it: counts."""
    fresh(env)
    for color in ("red", "green", "blue"):
        put(env, color, FAR[color])
    blue = pos(env, "blue")
    put(env, "red", blue[:2] + np.array([0.012, 0.012]), level=1, yaw=np.pi / 4)
    run(env, 30)
    assert env.task.score == 0.5


def test_top_block_overhang_of_the_joint_centre_of_mass_tips_the_stack(env):
    """Red 1.8 cm off blue and green 1.8 cm further: each offset alone is under half an edge, but red and
    green together sit 2.7 cm off blue's centre (> 2.25): the stack tips and never completes."""
    fresh(env)
    stack(env, [(0.018, 0.0), (0.018, 0.0)])
    run(env, 40)
    assert "stack_complete" not in env.task.reached


def test_opposite_offsets_balance(env):
    """Red 1.5 cm one way, green 1.5 cm back: the joint centre of mass is 0.75 cm off blue: stable, counts."""
    fresh(env)
    stack(env, [(0.015, 0.0), (-0.015, 0.0)])
    run(env, 30)
    assert env.task.score == 1.0


def test_support_margin_matches_the_geometry(env):
    """The margin the detector uses is the distance from the centre of mass to the tipping edge."""
    fresh(env)
    stack(env, [(0.01, 0.0), (0.0, 0.0)], yaws=(0.0, 0.0, 0.0))
    margin = env.task.support_margin(env.physics, ("red",), "blue")
    assert margin == pytest.approx(HALF - 0.01, abs=0.0015)    # blocks settle ~1 mm when released


# ----------------------------------------------------------------- released: the whole robot
def test_a_stack_pinned_by_an_arm_link_is_not_released(env):
    """The full stack pressed against the arm's base link (no hand contact): not released, so not complete;
    the same stack 1 cm away from the arm is complete."""
    task, physics = fresh(env)
    direction = np.array([1.0, 1.0]) / np.sqrt(2)
    yaw = np.pi / 4                                   # a face turned to the base
    spans = {"blue": 0, "red": 1, "green": 2}
    for color in task.blocks:
        put(env, color, FAR[color])
    for color, level in spans.items():
        zs = np.linspace(level * BLOCK_SIZE + 0.003, (level + 1) * BLOCK_SIZE - 0.003, 7)
        reach = max(arm_base_surface(env, z, direction) for z in zs) + HALF
        put(env, color, direction * (reach - 0.0005), level, yaw)
    for color in task.blocks:
        push(env, color, -0.3 * np.r_[direction, 0.0])   # leaning on the arm, less than block-block friction
    try:
        flags = run(env, 20)
        assert any(touches_arm_link(env, c) for c in task.blocks), "fixture: the stack does not touch the arm"
        assert not any(task.touches_hand(physics, task.blocks[c]) for c in task.blocks)
        assert not flags["stack_complete"] and task.score < 1.0
    finally:
        clear_pushes(env)
    fresh(env)
    for color, level in spans.items():
        zs = np.linspace(level * BLOCK_SIZE + 0.003, (level + 1) * BLOCK_SIZE - 0.003, 7)
        reach = max(arm_base_surface(env, z, direction) for z in zs) + HALF
        put(env, color, direction * (reach + 0.01), level, yaw)
    run(env, 30)
    assert env.task.score == 1.0


# ----------------------------------------------------------------- scripted cheaters
def test_dropping_red_from_height_onto_blue_counts_once_it_rests(env):
    """A drop is a placement if the block ends stable on blue (5 cm, centred): 0.5, at rest only."""
    fresh(env)
    for color in ("red", "green", "blue"):
        put(env, color, FAR[color])
    blue = pos(env, "blue")
    place_on_table(env.physics, env.task, "red", blue[:2], z=blue[2] + BLOCK_SIZE + 0.05)
    forward(env)
    flags = run(env, 1)
    assert not flags["red_on_blue"] and pos(env, "red")[2] > blue[2] + BLOCK_SIZE + 0.02, "counted while falling"
    run(env, 40)
    assert env.task.score == 0.5


def test_knocking_red_off_after_the_milestone_keeps_the_latched_score_and_is_labelled(env):
    fresh(env)
    trace = EpisodeTrace(env)
    stack(env, [(0.0, 0.0), (0.0, 0.0)], order=("blue", "red"))
    run(env, 10, trace=trace)
    assert env.task.score == 0.5
    put(env, "red", pos(env, "blue")[:2] + (0.1, 0.0))     # undone
    run(env, 10, trace=trace)
    assert env.task.score == 0.5 and not env.task.last_flags["red_on_blue"]
    assert trace.label(None) == "undid_milestone"
