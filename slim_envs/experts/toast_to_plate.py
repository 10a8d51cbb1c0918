"""Scripted expert for ``toast_to_plate``: pinch the toast's crust from above, pull it up out of the slot,
carry it over the plate while turning the wrist so the slice tips over nearly flat, lower it, let go,
slide the fingers out along the slice and retreat.

Reads ``privileged``: toast_pos, toast_quat (faces normal to body y, crust top at +z), toast_height,
toast_lowest_z, toaster_pos, toaster_top_z, plate_pos, plate_height.
"""
from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from slim_envs.numerics import dot, norm
from slim_envs.experts.base import CLOSE, OPEN, ScriptedExpert, down_quat_with_yaw, quat_axis, wrap_half_turn
from slim_envs.experts.phases import (
    Now, Phase, Pose, Round, after_steps, at_height, at_target, both, closure_below, gripper_settled, held, raised,
    tcp,
)
from slim_envs.robot.controller import rotation_error
from slim_envs.registry import register_expert

GRASP_DEPTH = 0.022       # tool centre this far below the toast's top (the fingertips pinch at the site)
APPROACH_DZ = 0.06        # start the descent this far above the grasp point
PINCH_OFFSET = -0.013     # the fingers close on a point 1.3 cm along the tool site's -y axis
CLOSE_MIN_STEPS = 10      # keep squeezing at least this long before pulling
CLEAR_DZ = 0.03           # pull up until the toast's bottom is this far above the toaster's top
CARRY_Z = 0.30            # tool centre height while carrying (the hanging slice clears the toaster)
# Placing: the tool points along the tangent of the circle round the robot's base, TILT below the horizontal,
# closing axis in the vertical plane, so the slice (held at its crust, beyond the fingertips) hangs nearly
# flat with its far edge lowest. A horizontal tool cannot get low: the hand's housing hits the table.
TILT = np.deg2rad(25.0)
# m, where the slice's centre is let go, from the plate's centre along the tool's direction: sliding the
# fingers out drags the slice ~2 cm back toward the hand before it settles (measured over trials 0-29).
PLACE_OFFSET = 0.015
DROP_GAP = 0.008          # let go with the slice's lowest point this far above the plate rim
# Letting go: loosen the fingers only partly (closure ~0.75 frees the 1.3 cm slice) so the lower ones do not
# swing down into the table; open fully once the hand is clear.
RELEASE_GRIP = 0.5
RELEASE_CLOSURE = 0.8
RELEASE_MIN_STEPS = 5
WITHDRAW = 0.08           # after letting go, pull the hand back this far horizontally ...
RETREAT_DZ = 0.08         # ... then rise this much
PULL_SPEED = 0.3          # fraction of the maximum step while pulling out (a jerk shakes the slice loose)
CARRY_SPEED = 0.5
LOWER_SPEED = 0.4
GRASP_JITTER = (0.008, 0.003)   # m, seeded noise on the grasp point: along the slice's width, depth
DROP_JITTER = 0.006       # m, seeded noise on where the slice is let go over the plate
DESCEND_SPEED = 0.5
WITHDRAW_SPEED = 0.5
APPROACH_TOL = 0.012      # m, how close the waypoints over the toaster and the plate must get
DROP_TOL = 0.008          # m, ... and the pose the slice is let go from
WITHDRAW_TOL = 0.015
RETREAT_TOL = 0.02


def _quat_from_axes(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the right-handed frame with these (orthonormal) x and z axes."""
    mat = np.column_stack([x, np.cross(z, x), z])
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat




@dataclasses.dataclass(frozen=True)
class Draws:
    """One episode's values, drawn (or read) at its first observation in this order."""
    tcp_yaw: float            # the tool's yaw at the start: every turn of the wrist is the shorter one from it
    grasp_jitter: np.ndarray  # along the slice's width, depth (scaled by GRASP_JITTER)
    drop_jitter: np.ndarray
    plate_xy: np.ndarray
    toaster_xy: np.ndarray


def grasp_pose(now: Now) -> Pose:
    """Pinching the crust across the slice's thickness, GRASP_DEPTH below its top (frozen when first asked)."""
    def pose(n: Now) -> Pose:
        p, tcp_yaw, grasp_jitter = n.priv, n.values.tcp_yaw, n.values.grasp_jitter
        axes = [quat_axis(p["toast_quat"], i) for i in range(3)]
        want = math.atan2(axes[1][1], axes[1][0])          # close across the slice's thickness
        quat = down_quat_with_yaw(tcp_yaw + wrap_half_turn(want - tcp_yaw))
        top = np.asarray(p["toast_pos"], float) + 0.5 * float(p["toast_height"][0]) * axes[2]
        point = top + grasp_jitter[0] * axes[0] - (GRASP_DEPTH + grasp_jitter[1]) * axes[2]
        return point - PINCH_OFFSET * quat_axis(quat, 1), quat
    return now.hold("grasp", pose)


def toast_out(now: Now) -> bool:
    """The slice's bottom is CLEAR_DZ above the toaster's top."""
    p = now.priv
    return float(p["toast_lowest_z"][0]) > float(p["toaster_top_z"][0]) + CLEAR_DZ


def place_quat(now: Now) -> np.ndarray:
    """Along the tangent of the circle round the robot's base (pointing outward folds the elbow onto its
    limit, inward reaches past the plate), toward the toaster's side so the wrist, behind the hand, stays
    clear of the toaster; thumb up or down, whichever is the smaller turn of the wrist."""
    def choose(n: Now) -> np.ndarray:
        plate_xy, toaster_xy = n.values.plate_xy, n.values.toaster_xy
        radial = np.append(plate_xy / norm(plate_xy), 0.0)
        tangent = np.array([-radial[1], radial[0], 0.0])
        if dot(tangent[:2], toaster_xy - plate_xy) < 0:
            tangent = -tangent
        down = np.array([0.0, 0.0, -1.0])
        z = math.cos(TILT) * tangent + math.sin(TILT) * down
        x_up = math.sin(TILT) * tangent - math.cos(TILT) * down
        quat_now = n.tcp()[1]
        options = [_quat_from_axes(sign * x_up, z) for sign in (1.0, -1.0)]
        return min(options, key=lambda q: norm(rotation_error(q, quat_now)))
    return now.hold("place_quat", choose)


def _tcp_from_toast(now: Now) -> np.ndarray:
    return now.tcp()[0] - np.asarray(now.priv["toast_pos"], float)


def _toast_goal(now: Now, quat: np.ndarray) -> np.ndarray:
    return (np.asarray(now.priv["plate_pos"], float) + now.values.drop_jitter
            + PLACE_OFFSET * quat_axis(quat, 2) * np.array([1, 1, 0]))


def carry_pose(now: Now) -> Pose:
    """Over the plate at CARRY_Z; the slice's offset from the tool centre changes while the wrist turns, so
    it is measured live."""
    quat = place_quat(now)
    point = _toast_goal(now, quat) + _tcp_from_toast(now)
    return np.array([point[0], point[1], CARRY_Z]), quat


def drop_pose(now: Now) -> Pose:
    """Down until the slice's lowest point is DROP_GAP above the plate rim (frozen when first asked)."""
    def pose(n: Now) -> Pose:
        p = n.priv
        quat = place_quat(n)
        point = _toast_goal(n, quat) + _tcp_from_toast(n)
        rim = float(p["plate_pos"][2]) + float(p["plate_height"][0])
        z = n.tcp()[0][2] - (float(p["toast_lowest_z"][0]) - rim - DROP_GAP)
        return np.array([point[0], point[1], z]), quat
    return now.hold("drop", pose)


RELEASED = held("release", tcp)


def withdrawn(now: Now) -> Pose:
    """Slide the loosened fingers out from under the slice's edge, horizontally back along the tool's
    direction, before rising: lifting (straight up or along the tilted tool axis) would hook the lower
    fingers under the slice and flip it off the plate."""
    point, quat = RELEASED(now)
    back = quat_axis(quat, 2) * np.array([1.0, 1.0, 0.0])
    return point - WITHDRAW * back / norm(back), quat


LET_GO = both(closure_below(RELEASE_CLOSURE), after_steps(RELEASE_MIN_STEPS))

PLAN = (
    #     name        target                           gripper       exit test                         steps speed
    Phase("approach", raised(grasp_pose, APPROACH_DZ), OPEN,         at_target(APPROACH_TOL),          120),
    Phase("descend",  grasp_pose,                      OPEN,         at_target(),                      60,  DESCEND_SPEED),
    Phase("close",    grasp_pose,                      CLOSE,        gripper_settled(CLOSE_MIN_STEPS), 40),
    Phase("pull",     at_height(grasp_pose, CARRY_Z),  CLOSE,        toast_out,                        100, PULL_SPEED),
    Phase("carry",    carry_pose,                      CLOSE,        at_target(APPROACH_TOL),          150, CARRY_SPEED),
    Phase("lower",    drop_pose,                       CLOSE,        at_target(DROP_TOL),              60,  LOWER_SPEED),
    Phase("release",  RELEASED,                        RELEASE_GRIP, LET_GO,                           20),
    Phase("withdraw", withdrawn,                       RELEASE_GRIP, at_target(WITHDRAW_TOL),          40,  WITHDRAW_SPEED),
    Phase("retreat",  raised(withdrawn, RETREAT_DZ),   OPEN,         at_target(RETREAT_TOL),           40),
)


@register_expert("toast_to_plate")
class ToastToPlateExpert(ScriptedExpert):
    task_id = "toast_to_plate"

    def plan(self, obs: dict) -> list[Round]:
        _, tcp_quat = self.tcp(obs)
        priv = obs["privileged"]
        return [Round(PLAN, Draws(
            tcp_yaw=math.atan2(*quat_axis(tcp_quat, 0)[1::-1]),
            grasp_jitter=self.jitter(1.0, 2) * np.asarray(GRASP_JITTER),
            drop_jitter=self.jitter(DROP_JITTER) * np.array([1, 1, 0]),
            plate_xy=np.asarray(priv["plate_pos"], float)[:2],
            toaster_xy=np.asarray(priv["toaster_pos"], float)[:2]))]
