"""Scripted expert for ``carrot_in_bowl``: approach, descend, grasp, lift, carry, lower, release, retreat, open.

The carrot is pinched across its axis near its thick crown end, carried so that its centre (not the tool
centre) comes over the bowl, lowered until it hangs ~1.5 cm above the bowl floor and let go with the fingers
opened only part way (fully open, they catch on the bowl wall); the hand opens fully once clear of the bowl.

Reads ``privileged``: carrot_pos, carrot_quat (long axis = body +x, crown at -x), bowl_pos.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from slim_envs.experts.base import CLOSE, OPEN, ScriptedExpert, down_quat_with_yaw, quat_axis, wrap_half_turn
from slim_envs.experts.phases import (
    Now, Phase, Pose, Round, at_height, at_target, closure_below, drawn, gripper_settled, held, tcp, tcp_above,
)
from slim_envs.registry import register_expert

APPROACH_Z = 0.12
CARRY_Z = 0.16
GRASP_DZ = -0.006         # tool centre this far below the carrot's origin height (the fingertips then wrap
                          # below the root's equator without reaching the table)
RELEASE_Z = 0.035         # carrot centre height above the bowl bottom when releasing: it rests at ~0.02,
                          # and a longer fall punches the soft contact through the bowl's 6 mm floor
RELEASE_END_Z = 0.03      # ... and its lower end at least this high, so a carrot tilted in the grasp is not
                          # pushed into the floor by the hand
CARROT_HALF_LENGTH = 0.06
CROWN_OFFSET = 0.02       # grasp this far from the carrot's origin toward the thick crown end (m): the
                          # root is widest there and its centre of mass sits 1.5 cm crown-ward
LIFT_SPEED = 0.4          # fraction of the maximum step while lifting (a jerk shakes the carrot loose)
CARRY_SPEED = 0.5
LOWER_SPEED = 0.6
CLOSE_MIN_STEPS = 10      # keep squeezing at least this long before lifting
PINCH_OFFSET = -0.013     # the fingers close on a point 1.3 cm along the tool site's -y axis
RELEASE_GRIPPER = -0.2    # open only to closure 0.4 inside the bowl: enough to free the carrot (pinched at
                          # ~0.8); wider, the thumb presses on the bowl wall and the fingers stall
GRASP_JITTER = 0.004      # m, seeded noise on the grasp point (x, y)
DROP_JITTER = 0.01        # m, seeded noise on where the carrot's centre is released over the bowl
APPROACH_Z_JITTER = 0.015 # m, seeded noise on the approach height
APPROACH_TOL = 0.015      # m, "close enough" for waypoints in free space
HEIGHT_TOL = 0.02         # m, the lift and the retreat end this close below their height
DESCEND_SPEED = 0.6
RELEASED_CLOSURE = 0.45   # the fingers have let go of the carrot (its pinch holds them at ~0.8)
OPEN_CLOSURE = 0.1        # the hand is fully open




@dataclasses.dataclass(frozen=True)
class Draws:
    """One episode's values, drawn at its first observation in this order."""
    grasp_jitter: np.ndarray
    drop_jitter: np.ndarray
    approach_z: float
    tcp_yaw: float            # the tool's yaw at the start: every turn of the wrist is the shorter one from it


def grasp_quat(now: Now) -> np.ndarray:
    """Tool down, closing across the carrot, frozen when first asked for."""
    def across(n: Now) -> np.ndarray:
        axis = quat_axis(n.priv["carrot_quat"], 0)
        want = math.atan2(axis[1], axis[0]) + np.pi / 2      # close across the carrot
        tcp_yaw = n.values.tcp_yaw
        return down_quat_with_yaw(tcp_yaw + wrap_half_turn(want - tcp_yaw))   # the shorter turn
    return now.hold("grasp_quat", across)


def grasp_pose(now: Now) -> Pose:
    """The pinch point CROWN_OFFSET toward the crown from the carrot's origin, GRASP_DZ below it."""
    p = now.priv
    quat = grasp_quat(now)
    point = np.asarray(p["carrot_pos"], float) - CROWN_OFFSET * quat_axis(p["carrot_quat"], 0) + now.values.grasp_jitter
    point = point - PINCH_OFFSET * quat_axis(quat, 1) + np.array([0.0, 0.0, GRASP_DZ])
    return point, quat


def carry_pose(now: Now) -> Pose:
    """Over the bowl at CARRY_Z with the carrot's centre, not the tool centre, over it: the pinch is off the
    carrot's middle, and a root released off-centre ends with one end on the rim. The offset is frozen at
    the start of the carry so a carrot swinging in the grasp does not shake the target."""
    p = now.priv
    offset = now.hold("tcp_from_carrot", lambda n: n.tcp()[0] - np.asarray(n.priv["carrot_pos"], float))
    point = np.asarray(p["bowl_pos"], float) + now.values.drop_jitter + offset * np.array([1, 1, 0])
    return np.array([point[0], point[1], CARRY_Z]), grasp_quat(now)


def drop_pose(now: Now) -> Pose:
    """Down over the bowl: a height for the carrot's centre, then the tool centre at the offset it holds
    the carrot at now."""
    point, quat = carry_pose(now)
    p = now.priv
    drop = max(RELEASE_Z, RELEASE_END_Z + CARROT_HALF_LENGTH * abs(quat_axis(p["carrot_quat"], 0)[2]))
    tcp_above_carrot = now.tcp()[0][2] - float(p["carrot_pos"][2])
    return np.array([point[0], point[1], float(p["bowl_pos"][2]) + drop + tcp_above_carrot]), quat


GRASPED = held("grasp", grasp_pose)
RELEASED = held("release", tcp)
OVER_CARROT = at_height(grasp_pose, drawn("approach_z"))
LIFTED = tcp_above(CARRY_Z - HEIGHT_TOL)

PLAN = (
    #     name        target                        gripper          exit test                         steps speed
    Phase("approach", OVER_CARROT,                  OPEN,            at_target(APPROACH_TOL),          120),
    Phase("descend",  grasp_pose,                   OPEN,            at_target(),                      60,  DESCEND_SPEED),
    Phase("close",    GRASPED,                      CLOSE,           gripper_settled(CLOSE_MIN_STEPS), 40),
    Phase("lift",     at_height(GRASPED, CARRY_Z),  CLOSE,           LIFTED,                           80,  LIFT_SPEED),
    Phase("carry",    carry_pose,                   CLOSE,           at_target(APPROACH_TOL),          150, CARRY_SPEED),
    Phase("lower",    drop_pose,                    CLOSE,           at_target(),                      60,  LOWER_SPEED),
    Phase("release",  RELEASED,                     RELEASE_GRIPPER, closure_below(RELEASED_CLOSURE),  20),
    Phase("retreat",  at_height(RELEASED, CARRY_Z), RELEASE_GRIPPER, LIFTED,                           40),
    Phase("open",     at_height(RELEASED, CARRY_Z), OPEN,            closure_below(OPEN_CLOSURE),      20),
)


@register_expert("carrot_in_bowl")
class CarrotInBowlExpert(ScriptedExpert):
    task_id = "carrot_in_bowl"

    def plan(self, obs: dict) -> list[Round]:
        _, tcp_quat = self.tcp(obs)
        return [Round(PLAN, Draws(
            grasp_jitter=self.jitter(GRASP_JITTER) * np.array([1, 1, 0]),
            drop_jitter=self.jitter(DROP_JITTER) * np.array([1, 1, 0]),
            approach_z=APPROACH_Z + self.rng.uniform(-APPROACH_Z_JITTER, APPROACH_Z_JITTER),
            tcp_yaw=math.atan2(*quat_axis(tcp_quat, 0)[1::-1])))]
