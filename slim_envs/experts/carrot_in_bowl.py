"""Scripted expert for ``carrot_in_bowl``: approach, descend, grasp, lift, carry, lower, release, retreat, open.

The carrot is pinched across its axis near its thick crown end, carried so that its centre (not the tool
centre) comes over the bowl, lowered until it hangs ~1.5 cm above the bowl floor and let go with the fingers
opened only part way (fully open, they catch on the bowl wall); the hand opens fully once clear of the bowl.

Reads ``privileged``: carrot_pos, carrot_quat (long axis = body +x, crown at -x), bowl_pos.
"""
from __future__ import annotations

import math

import numpy as np

from slim_envs.experts.base import (
    CLOSE, OPEN, Phase, ScriptedExpert, at_height, down_quat_with_yaw, quat_axis, wrap_half_turn,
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


@register_expert("carrot_in_bowl")
class CarrotInBowlExpert(ScriptedExpert):
    task_id = "carrot_in_bowl"

    def plan(self, obs: dict) -> list[Phase]:
        _, tcp_quat = self.tcp(obs)
        grasp_jitter = self.jitter(GRASP_JITTER) * np.array([1, 1, 0])
        drop_jitter = self.jitter(DROP_JITTER) * np.array([1, 1, 0])
        approach_z = APPROACH_Z + self.rng.uniform(-0.015, 0.015)
        tcp_yaw = math.atan2(*quat_axis(tcp_quat, 0)[1::-1])

        hold = self.hold

        def grasp_quat(o):
            def yaw(oo):
                axis = quat_axis(oo["privileged"]["carrot_quat"], 0)
                want = math.atan2(axis[1], axis[0]) + np.pi / 2      # close across the carrot
                return down_quat_with_yaw(tcp_yaw + wrap_half_turn(want - tcp_yaw))   # the shorter turn
            return hold(o, "grasp_quat", yaw)

        def grasp_pose(o):
            p = o["privileged"]
            quat = grasp_quat(o)
            point = np.asarray(p["carrot_pos"], float) - CROWN_OFFSET * quat_axis(p["carrot_quat"], 0) + grasp_jitter
            point = point - PINCH_OFFSET * quat_axis(quat, 1) + np.array([0.0, 0.0, GRASP_DZ])
            return point, quat


        def carry_pose(o):
            # Put the carrot's centre, not the tool centre, over the bowl: the pinch is off the carrot's
            # middle, and a root released off-centre ends with one end on the rim. The offset is frozen at
            # the start of the carry so a carrot swinging in the grasp does not shake the target.
            p = o["privileged"]
            offset = hold(o, "tcp_from_carrot",
                          lambda oo: self.tcp(oo)[0] - np.asarray(oo["privileged"]["carrot_pos"], float))
            point = np.asarray(p["bowl_pos"], float) + drop_jitter + offset * np.array([1, 1, 0])
            return np.array([point[0], point[1], CARRY_Z]), grasp_quat(o)

        def drop_pose(o):
            point, quat = carry_pose(o)
            p = o["privileged"]
            # Height for the carrot's centre, then the tool centre at the offset it holds the carrot at now.
            drop = max(RELEASE_Z, RELEASE_END_Z + CARROT_HALF_LENGTH * abs(quat_axis(p["carrot_quat"], 0)[2]))
            tcp_above_carrot = self.tcp(o)[0][2] - float(p["carrot_pos"][2])
            return np.array([point[0], point[1], float(p["bowl_pos"][2]) + drop + tcp_above_carrot]), quat

        grasped = lambda o: hold(o, "grasp", grasp_pose)
        released = lambda o: hold(o, "release", self.tcp)
        return [
            Phase("approach", at_height(grasp_pose, approach_z), OPEN,
                  lambda o, e: e.at_target(o, e.phases[0], 0.015), max_steps=120),
            Phase("descend", grasp_pose, OPEN, lambda o, e: e.at_target(o, e.phases[1]), max_steps=60, speed=0.6),
            Phase("close", grasped, CLOSE, lambda o, e: e.gripper_settled(o, min_steps=CLOSE_MIN_STEPS), max_steps=40),
            Phase("lift", at_height(grasped, CARRY_Z), CLOSE, lambda o, e: e.tcp(o)[0][2] > CARRY_Z - 0.02,
                  max_steps=80, speed=LIFT_SPEED),
            Phase("carry", carry_pose, CLOSE, lambda o, e: e.at_target(o, e.phases[4], 0.015),
                  max_steps=150, speed=CARRY_SPEED),
            Phase("lower", drop_pose, CLOSE, lambda o, e: e.at_target(o, e.phases[5]), max_steps=60,
                  speed=LOWER_SPEED),
            Phase("release", released, RELEASE_GRIPPER, lambda o, e: e.gripper_closure(o) < 0.45, max_steps=20),
            Phase("retreat", at_height(released, CARRY_Z), RELEASE_GRIPPER,
                  lambda o, e: e.tcp(o)[0][2] > CARRY_Z - 0.02, max_steps=40),
            Phase("open", at_height(released, CARRY_Z), OPEN, lambda o, e: e.gripper_closure(o) < 0.1, max_steps=20),
        ]
