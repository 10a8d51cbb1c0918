"""toast_to_plate milestones on hand-placed states, the layout, and one expert episode."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from slim_envs import protocol
from slim_envs.env import make
from slim_envs.experts import ExpertPolicy
from slim_envs.tasks.layout import place_on_table
from tests.helpers.sim import settle

LYING_FLAT = (np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0)   # faces up: the slice's +y turned onto +z


@pytest.fixture()
def env():
    e = make("toast_to_plate", trial=0, render=False)
    e.reset()
    yield e
    e.close()


def lay_toast(env, xy, z_above: float = 0.002) -> None:
    """Put the slice lying flat, its lowest point ``z_above`` above the table at ``xy``."""
    task, physics = env.task, env.physics
    z = 0.5 * task.toast_spec.dims["thickness"] + z_above
    place_on_table(physics, task, "toast", xy, z=z, base_quat=LYING_FLAT)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)


def test_layout_starts_with_the_toast_standing_in_the_slot(env):
    task, physics = env.task, env.physics
    settle(env, 10)
    toast_pos, _ = task.object_pose(physics, "toast")
    toaster_pos, _ = task.object_pose(physics, "toaster")
    plate_pos, _ = task.object_pose(physics, "plate")
    floor_z = toaster_pos[2] + task.toaster_spec.sites["slot_floor"][2]
    assert np.linalg.norm(toast_pos[:2] - toaster_pos[:2]) < 0.02
    assert abs(task.toast_lowest_z(physics) - floor_z) < 0.002, "the slice sank into or floats above the slot floor"
    assert task.toast_lowest_z(physics) < task.toaster_top_z(physics)
    assert np.linalg.norm(plate_pos[:2] - toaster_pos[:2]) >= 0.23


def test_layouts_differ_between_trials_and_repeat_within_one():
    digests = []
    for trial in (0, 1, 0):
        e = make("toast_to_plate", trial=trial, render=False)
        e.reset()
        digests.append(e.episode.layout_digest)
        e.close()
    assert digests[0] == digests[2] != digests[1]


def test_toast_in_the_slot_scores_nothing(env):
    flags = settle(env, 10)
    assert flags == {"toast_grasped": False, "toast_on_plate": False}
    assert env.task.score == 0.0


def test_toast_held_above_the_toaster_is_grasped(env):
    """Put the slice between the open fingers with gravity off, close the hand, turn gravity on."""
    task, physics = env.task, env.physics
    model = physics.model.ptr
    tcp, rot = task.robot.tcp_pose(physics)
    # Faces across the closing axis (tool x), the crust top 2.2 cm above the tool centre (the tool points
    # down), centred on the point the fingers close on (1.3 cm along the tool's -y).
    yaw = np.arctan2(rot[1, 0], rot[0, 0]) - np.pi / 2
    centre = tcp - 0.013 * rot[:, 1] + np.array([0.0, 0.0, 0.022 - task.toast_spec.dims["height"] / 2])
    place_on_table(physics, task, "toast", centre[:2], yaw=yaw, z=centre[2])
    mujoco.mj_forward(model, physics.data.ptr)
    gravity = model.opt.gravity.copy()
    model.opt.gravity[:] = 0
    settle(env, 25, gripper=1.0)
    model.opt.gravity[:] = gravity
    flags = settle(env, 20, gripper=1.0)
    assert task.toast_lowest_z(physics) > task.toaster_top_z(physics), "the slice fell out of the hand"
    assert flags["toast_grasped"] and not flags["toast_on_plate"]
    assert task.score == 0.5


def test_toast_lying_on_the_plate_is_success(env):
    task, physics = env.task, env.physics
    plate_pos, _ = task.object_pose(physics, "plate")
    lay_toast(env, plate_pos[:2], z_above=task.plate_spec.dims["height"] + 0.003)
    flags = settle(env, 30)
    assert flags["toast_on_plate"] and not flags["toast_grasped"]
    assert task.score == 1.0 and "toast_on_plate" in task.reached


def test_toast_on_the_table_next_to_the_plate_is_not_success(env):
    task, physics = env.task, env.physics
    plate_pos, _ = task.object_pose(physics, "plate")
    toaster_pos, _ = task.object_pose(physics, "toaster")
    away = (plate_pos[:2] - toaster_pos[:2]) / np.linalg.norm(plate_pos[:2] - toaster_pos[:2])
    lay_toast(env, plate_pos[:2] + 0.11 * away)
    flags = settle(env, 20)
    assert not flags["toast_on_plate"] and task.score == 0.0


def test_toast_leaning_from_the_table_onto_the_plate_is_not_success(env):
    """One edge on the table, the other on the rim: the plate alone does not support it."""
    task, physics = env.task, env.physics
    plate_pos, _ = task.object_pose(physics, "plate")
    toaster_pos, _ = task.object_pose(physics, "toaster")
    away = (plate_pos[:2] - toaster_pos[:2]) / np.linalg.norm(plate_pos[:2] - toaster_pos[:2])
    place_on_table(physics, task, "toast", plate_pos[:2] + 0.075 * away, z=0.03,
                   yaw=np.arctan2(away[1], away[0]) + np.pi / 2, base_quat=LYING_FLAT)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    flags = settle(env, 30)
    assert task.contacts_between(physics, task.body_geoms(physics, task.toast), task.table_geoms(physics)) > 0
    assert not flags["toast_on_plate"] and task.score == 0.0


def test_expert_puts_the_toast_on_the_plate(env):
    task = env.task
    ts = env.reset()
    policy = ExpertPolicy()
    policy.reset(ts.observation["instruction"], seed=protocol.policy_seed("toast_to_plate", 0, "nominal"))
    while not ts.last():
        ts = env.step(policy.act(ts.observation)[0])
    assert task.score == 1.0 and task.reached["toast_grasped"] < task.reached["toast_on_plate"]
    assert task.steps < task.INFO.horizon


def test_a_toaster_that_leaves_no_room_for_the_plate_is_drawn_again():
    """val trial 2's first toaster draw leaves the plate no room (it raised before the redraw rule); the
    protocol's test trials keep the layouts they were scored and demonstrated on (the committed expert
    results hold their digests)."""
    import json
    from pathlib import Path

    e = make("toast_to_plate", trial=2, render=False, split="val")
    e.reset()
    toaster, _ = e.task.object_pose(e.physics, "toaster")
    plate, _ = e.task.object_pose(e.physics, "plate")
    assert np.linalg.norm(plate[:2] - toaster[:2]) >= 0.23
    e.close()
    results = Path(__file__).resolve().parents[1] / "leaderboard" / "submissions" / "expert" / "results.json"
    recorded = {r["trial"]: r["layout_digest"] for r in json.loads(results.read_text())["per_episode"]
                if r["task"] == "toast_to_plate" and r["condition"] == "nominal"}
    e = make("toast_to_plate", trial=0, render=False)
    for trial, digest in sorted(recorded.items()):
        e.set_trial(trial)
        e.reset()
        assert e.episode.layout_digest == digest, trial
    e.close()
