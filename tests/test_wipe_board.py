"""wipe_board milestones and erasing on hand-placed states (no expert involved)."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from slim_envs.arena import WORKSPACE_CAMERA
from slim_envs.env import make
from slim_envs.experts.wipe_board import GRASP_HEIGHT
from slim_envs.spec import MAX_DELTA_POS
from slim_envs.tasks.layout import place_on_table
from tests.helpers.sim import settle

HOLD = np.array([0, 0, 0, 0, 0, 0, -1], np.float32)    # arm holds its home pose, hand open
SLIDE_SPEED = 0.2      # m/s given to the eraser at each control step; felt friction stops it within ~0.05 m
PRESS_N = 3.0          # N pushing the eraser down (a hand would): above the 4x-weight (1.96 N) wipe threshold


@pytest.fixture()
def env():
    e = make("wipe_board", trial=0, render=False)
    e.reset()
    yield e
    e.close()


def board_frame(env):
    """(origin, rotation, face height) of the whiteboard."""
    pos, quat = env.task.object_pose(env.physics, "whiteboard")
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, quat)
    return pos, rot.reshape(3, 3), pos[2] + env.task.board_spec.dims["surface_z"]


def board_yaw(env) -> float:
    _, rot, _ = board_frame(env)
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def marks_local(env) -> tuple[np.ndarray, np.ndarray]:
    """Board-frame xy of every mark cell, and which of them hold an unerased mark."""
    priv = env.task.privileged(env.physics)
    origin, rot, _ = board_frame(env)
    return (priv["mark_pos"] - origin) @ rot[:, :2], priv["mark_present"] > 0.5


def put_eraser(env, local_xy, height: float) -> None:
    """Eraser felt centre at board-frame ``local_xy``, ``height`` above the face, long axis along the board."""
    origin, rot, surface = board_frame(env)
    world = origin + rot[:, :2] @ np.asarray(local_xy, float)
    place_on_table(env.physics, env.task, "eraser", world[:2], yaw=board_yaw(env), z=surface + height)
    mujoco.mj_forward(env.physics.model.ptr, env.physics.data.ptr)


def eraser_dof(env) -> int:
    return env.task.object_addresses("eraser")[1]


def pressing(env, newtons: float) -> None:
    """Push the eraser down with ``newtons`` (an external force on its body, as a hand pressing it) until
    the next call (0 stops)."""
    body = env.task.scene.body_id(env.physics, env.task.eraser)
    env.physics.data.ptr.xfrc_applied[body] = (0.0, 0.0, -newtons, 0.0, 0.0, 0.0)


def slide(env, start, end, max_steps: int = 120, press: float = PRESS_N) -> None:
    """Set the eraser down on the board at ``start`` and slide it on its felt to ``end`` (board frame),
    pressed down with ``press`` newtons: at every control step it is given SLIDE_SPEED toward ``end`` and
    friction does the rest."""
    put_eraser(env, start, 0.0005)
    _, rot, _ = board_frame(env)
    end = np.asarray(end, float)
    qvel = env.physics.data.ptr.qvel
    dof = eraser_dof(env)
    pressing(env, press)
    try:
        for _ in range(max_steps):
            origin, _, _ = board_frame(env)
            here = (env.task.object_pose(env.physics, "eraser")[0] - origin) @ rot[:, :2]
            gap = end - here
            if np.linalg.norm(gap) < 0.005:
                break
            qvel[dof:dof + 3] = np.append(rot[:2, :2] @ (gap / np.linalg.norm(gap)) * SLIDE_SPEED, 0.0)
            qvel[dof + 3:dof + 6] = 0.0
            if env.step(HOLD).last():
                break
    finally:
        pressing(env, 0.0)


def test_fresh_board_has_marks_and_scores_nothing(env):
    cells, present = marks_local(env)
    half = np.asarray(env.task.board_spec.dims["face_half"])
    assert present.sum() >= 30
    assert np.all(np.abs(cells[present]) <= half), "a mark lies off the writing face"
    flags = settle(env, 10)
    assert flags == {"eraser_grasped": False, "board_wiped": False}
    assert env.task.privileged(env.physics)["erased_fraction"][0] == 0.0 and env.task.score == 0.0


def test_hovering_eraser_does_not_erase_and_a_pressed_one_does(env):
    cells, present = marks_local(env)
    target = cells[np.flatnonzero(present)[0]]
    model = env.physics.model.ptr
    gravity = model.opt.gravity.copy()
    model.opt.gravity[:] = 0                  # float 2 cm above the mark, felt face down
    try:
        put_eraser(env, target, 0.02)
        settle(env, 10)
    finally:
        model.opt.gravity[:] = gravity
    assert abs(env.task.object_pose(env.physics, "eraser")[0][2] - board_frame(env)[2] - 0.02) < 0.001
    assert not env.task.felt_on_board(env.physics)
    assert env.task.erased_fraction == 0.0
    assert marks_local(env)[1][np.flatnonzero(present)[0]], "the hovering eraser erased the mark under it"
    # Now let it rest on the board under its own weight: touching is not wiping.
    put_eraser(env, target, 0.0005)
    settle(env, 5)
    assert env.task.felt_on_board(env.physics)
    assert marks_local(env)[1][np.flatnonzero(present)[0]], "the felt erased under its own weight alone"
    # Pressed down (as a hand would), it erases the mark under it.
    pressing(env, PRESS_N)
    try:
        settle(env, 5)
    finally:
        pressing(env, 0.0)
    assert not marks_local(env)[1][np.flatnonzero(present)[0]], "the pressed felt did not erase the mark under it"


def test_sliding_in_contact_erases_the_swept_band_only(env):
    cells, present = marks_local(env)
    # The row of cells with the most marks; slide the felt (5 cm across, 10 cm long) along it.
    rows = np.round(cells[present, 1], 3)
    values, counts = np.unique(rows, return_counts=True)
    y0 = float(values[np.argmax(counts)])
    slide(env, (-0.095, y0), (0.095, y0))
    _, after = marks_local(env)
    band = present & (np.abs(cells[:, 1] - y0) < 0.02) & (np.abs(cells[:, 0]) < 0.14)
    outside = present & (np.abs(cells[:, 1] - y0) > 0.035)
    assert band.sum() >= 3
    assert not after[band].any(), f"{after[band].sum()} of {band.sum()} marks under the felt's path survived"
    assert after[outside].all(), "marks away from the felt's path were erased"
    assert 0.0 < env.task.erased_fraction < 1.0


def test_wiping_the_whole_face_is_success(env):
    half_y = env.task.board_spec.dims["face_half"][1]
    for y0 in np.linspace(-half_y + 0.02, half_y - 0.02, 5):    # rows 4 cm apart, the felt is 5 cm across
        slide(env, (-0.095, y0), (0.095, y0))
        if env.task.score == 1.0:
            break
    assert env.task.erased_fraction >= 0.9
    assert env.task.score == 1.0 and "board_wiped" in env.task.reached
    assert "eraser_grasped" not in env.task.reached


def test_wiped_threshold_is_ninety_percent(env):
    task = env.task
    marked = np.flatnonzero(task._marked)
    for fraction, wiped in ((0.85, False), (0.9, True)):
        task._erased[:] = False
        task._erased[marked[:int(np.ceil(fraction * len(marked)))]] = True
        assert task.evaluate(env.physics)["board_wiped"] is wiped, fraction


def move_tcp(env, target, gripper: float, steps: int) -> None:
    """Drive the tool centre toward ``target`` (orientation held) with gentle proportional actions (half the
    error per step, at most 6 mm: the arm lags its target, and a faster approach overshoots into the table)."""
    for _ in range(steps):
        action = np.zeros(7, np.float32)
        error = np.asarray(target) - env.task.robot.tcp_pose(env.physics)[0]
        action[:3] = np.clip(0.5 * error / MAX_DELTA_POS, -0.3, 0.3)
        action[6] = gripper
        env.step(action)


def test_eraser_held_off_the_table_is_grasped(env):
    """Put the eraser on the table under the open hand, lower the hand around its handle, close, lift."""
    task, physics = env.task, env.physics
    beside_board = np.array([0.25, 0.40, 0.10])           # clear of the board and of the eraser's own spot
    move_tcp(env, beside_board, -1.0, 40)
    tcp, rot = task.robot.tcp_pose(physics)
    # The fingers close on a point 1.3 cm along the tool site's -y axis; the handle's long axis goes along
    # the tool's y (across the closing axis x).
    felt = tcp - 0.013 * rot[:, 1]
    place_on_table(physics, task, "eraser", felt[:2], yaw=np.arctan2(rot[1, 1], rot[0, 1]), z=0.001)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    move_tcp(env, np.append(tcp[:2], GRASP_HEIGHT), -1.0, 40)
    flags = settle(env, 20, gripper=1.0)
    assert not flags["eraser_grasped"], "an eraser pinched on the table counts as grasped"
    move_tcp(env, beside_board, 1.0, 40)
    assert task.object_pose(physics, "eraser")[0][2] > 0.05, "the eraser fell out of the hand"
    assert task.last_flags["eraser_grasped"] and not task.last_flags["board_wiped"]
    assert task.score == 0.5 and task.erased_fraction == 0.0


def test_reset_redraws_the_same_marks(env):
    before = marks_local(env)[1].copy()
    rgba = env.physics.model.ptr.geom_rgba[env.task._cell_geoms].copy()
    slide(env, (-0.095, 0.0), (0.095, 0.0))
    slide(env, (-0.095, 0.04), (0.095, 0.04))
    assert env.task.erased_fraction > 0.0
    env.reset()
    assert env.task.erased_fraction == 0.0
    assert np.array_equal(marks_local(env)[1], before)
    assert np.array_equal(env.physics.model.ptr.geom_rgba[env.task._cell_geoms], rgba)


def _pixel_of(physics, camera: str, points: np.ndarray, size: int) -> np.ndarray:
    """(N, 2) integer (row, col) of world points in a camera's square image (pinhole model)."""
    model, data = physics.model.ptr, physics.data.ptr
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    local = (points - data.cam_xpos[cam]) @ data.cam_xmat[cam].reshape(3, 3)   # camera looks along -z, y up
    focal = size / 2 / np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    col = size / 2 + focal * local[:, 0] / -local[:, 2]
    row = size / 2 - focal * local[:, 1] / -local[:, 2]
    return np.stack([row, col], axis=1).astype(int)


def test_erased_marks_vanish_from_the_workspace_image():
    env = make("wipe_board", trial=0)
    try:
        before = env.reset().observation["workspace_rgb"].astype(float)
        start = env.physics.data.ptr.qpos[env.task.object_addresses("eraser")[0]:][:7].copy()
        _, present = marks_local(env)
        slide(env, (-0.095, 0.0), (0.095, 0.0))
        erased = present & ~marks_local(env)[1]
        assert erased.sum() >= 10 and env.task.score < 1.0    # (a finished episode would reset on the next step)
        # Back to where it started, so only the marks differ between the two pictures.
        place_on_table(env.physics, env.task, "eraser", start[:2], z=start[2], base_quat=start[3:7])
        after = env.step(HOLD).observation["workspace_rgb"].astype(float)
        size = after.shape[0]
        pix = _pixel_of(env.physics, WORKSPACE_CAMERA, env.task.privileged(env.physics)["mark_pos"][erased], size)
        gain = after.mean(axis=2)[pix[:, 0], pix[:, 1]] - before.mean(axis=2)[pix[:, 0], pix[:, 1]]
        # The ink (dark or saturated) turned into white board at most erased cells' pixels (a 1 cm cell is
        # ~2 pixels, so a few land on a neighbour that was never marked).
        assert (gain > 40).mean() > 0.7, f"brightness gain at erased marks: {np.round(gain, 0)}"
        changed = np.abs(after - before).max(axis=2) > 40
        assert changed.sum() >= erased.sum() // 2
    finally:
        env.close()
