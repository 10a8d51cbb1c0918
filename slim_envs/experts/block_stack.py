"""Scripted expert for ``block_stack``: two pick-and-place rounds, red onto blue, then green onto red.

Each round: approach above the block with the fingers half closed, descend, close in two stages, lift,
carry over the lower block (turning the held block to the lower block's yaw, so the stack's faces line
up), lower to just above it and wait for the arm to stop swaying, measure the held block's offset from the
tool again, descend the last few millimetres, wait again, release, retreat upward.

Reads ``privileged``: <color>_pos, <color>_quat (cube centre, faces along the body axes), block_size,
stack_order (indices into ("red", "green", "blue"), bottom block first).
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from slim_envs.numerics import norm
from slim_envs.experts.base import (
    CLOSE, OPEN, Phase, ScriptedExpert, at_height, down_quat_with_yaw, quat_axis, wrap_half_turn,
)
from slim_envs.registry import register_expert

COLORS = ("red", "green", "blue")   # the index space of privileged["stack_order"]
APPROACH_Z = 0.12        # tool centre height above a block's centre when arriving over it
APPROACH_Z_JITTER = 0.015   # m, seeded noise on that height
CARRY_Z = 0.16           # tool centre height while carrying: the held block (its bottom ~1.4 cm below the
                         # tool centre) clears a two-block stack by ~5 cm
GRASP_DZ = -0.008        # tool centre this far below the block's centre: the fingertips pinch the lower
                         # half of the faces, clear of the table
PINCH_OFFSET = -0.013    # the fingers close on a point 1.3 cm along the tool site's -y axis
PRE_PLACE_GAP = 0.03     # held block's bottom this far above the lower block's top before the slow descent
PLACE_GAP = 0.001        # ... and when the fingers open: it drops 1 mm (pressed onto the lower block instead,
                         # it sinks into the contact and springs out sideways when let go)
SEATED_GAP = 0.0005      # the held block's bottom within this of the lower block's top: it already sits there
DESCEND_SPEED = 0.6      # fractions of the maximum step: down onto a block,
LIFT_SPEED = 0.4         # lifting it (a jerk shakes the block loose),
CARRY_SPEED = 0.5        # carrying it,
LOWER_SPEED = 0.5        # lowering it over the stack,
PLACE_SPEED = 0.25       # the last few mm (slow, so the arm stops without swaying into the stack),
RETREAT_SPEED = 0.4      # and up from the released stack
HEIGHT_TOL = 0.02        # m, lift / retreat phases end this close below their height
CLOSE_MIN_STEPS = 10     # keep squeezing at least this long before lifting
# Gripper command while reaching for a block: fingers at ~0.5 rad (0.15 is fully open; a centred cube is
# touched at ~1.05 rad). Fully open they splay ~10 cm out along the closing axis and sweep neighbouring
# blocks and the stack.
PRESHAPE = -0.4
# Closing straight from PRESHAPE, the stronger thumb (finger_1) reaches the block first and shoves it along
# the table into fingers 2-3, so the grasp ends off-centre and sometimes with finger 2 missing the block.
# Closing in two stages, first to just short of contact (~0.8 rad; a centred cube is touched at ~1.05 rad)
# and then fully, brings all fingers in together and centres the block in the pinch.
PRECLOSE = 0.1
PRECLOSE_MIN_STEPS = 4
RELEASED_CLOSURE = 0.1   # gripper closure below which the fingers are clear of the block
GRASP_JITTER = 0.003     # m, seeded noise on the grasp point (x, y)
PLACE_JITTER = 0.004     # m, seeded noise on where the held block is put over the lower one
GRASP_TOL = 0.003        # m, how close to the grasp pose the descent must get (the pinch height matters)
APPROACH_TOL = 0.015     # m, "close enough" for waypoints in free space
PLACE_TOL = 0.002        # m, for the poses over the base, where the block's final position is decided
STEADY_STEPS = 3         # ... held for this many steps in a row (the arm sways a few mm for a while after a
                         # stop, and a block let go mid-sway lands off-centre)


def wrap_quarter_turn(angle: float) -> float:
    """The equivalent of ``angle`` in [-pi/4, pi/4): a cube pinched across two faces looks the same
    after a quarter turn."""
    return (angle + np.pi / 4) % (np.pi / 2) - np.pi / 4


def yaw_of(quat: np.ndarray) -> float:
    """Heading of a quaternion's body x axis in the world xy plane."""
    axis = quat_axis(quat, 0)
    return float(math.atan2(axis[1], axis[0]))


def _rotate_vec(quat: np.ndarray, vec: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(vec, float), np.asarray(quat, float))
    return out


@register_expert("block_stack")
class BlockStackExpert(ScriptedExpert):
    task_id = "block_stack"

    def plan(self, obs: dict) -> list[Phase]:
        p = obs["privileged"]
        order = [COLORS[int(i)] for i in p["stack_order"]]
        size = float(p["block_size"][0])
        phases: list[Phase] = []
        for lower, upper in zip(order[:-1], order[1:]):
            phases += self._pick_and_place(upper, lower, size)
        return phases

    def _grasp_yaw(self, obs: dict, block: str) -> float:
        """Tool yaw that closes across two opposite faces of ``block``. Of the two face pairs, take the one
        whose closing axis points most across the direction to the nearest other block: the open fingers
        splay far out along the closing axis and would knock that block (or the stack) over. Each choice
        turns the hand the shorter way (a pinch is symmetric under a half turn)."""
        p = obs["privileged"]
        pos = np.asarray(p[f"{block}_pos"], float)
        tcp_yaw = yaw_of(self.tcp(obs)[1])
        face_yaw = yaw_of(p[f"{block}_quat"])
        others = [np.asarray(p[f"{c}_pos"], float) for c in COLORS if c != block]
        nearest = min(others, key=lambda q: norm(q[:2] - pos[:2]))
        towards = math.atan2(nearest[1] - pos[1], nearest[0] - pos[0])
        candidates = [tcp_yaw + wrap_half_turn(face_yaw + k * np.pi / 2 - tcp_yaw) for k in (0, 1)]
        return min(candidates, key=lambda yaw: abs(math.cos(yaw - towards)))

    def _pick_and_place(self, block: str, base: str, size: float) -> list[Phase]:
        """Phases that pick ``block`` and put it on ``base``; targets are frozen under keys of this round."""
        tag = f"{block}_on_{base}"
        grasp_jitter = self.jitter(GRASP_JITTER) * np.array([1, 1, 0])
        place_jitter = self.jitter(PLACE_JITTER) * np.array([1, 1, 0])
        approach_z = APPROACH_Z + self.rng.uniform(-APPROACH_Z_JITTER, APPROACH_Z_JITTER)

        def hold(o, key, fn):
            return self.hold(o, f"{tag}/{key}", fn)

        def grasp_pose(o):
            def compute(oo):
                pos = np.asarray(oo["privileged"][f"{block}_pos"], float)
                quat = down_quat_with_yaw(self._grasp_yaw(oo, block))
                point = pos + grasp_jitter - PINCH_OFFSET * quat_axis(quat, 1) + np.array([0.0, 0.0, GRASP_DZ])
                return point, quat
            return hold(o, "grasp", compute)


        def grip(o):
            """The held block's offset and yaw in the tool frame, measured once when the carry starts (the
            grasp has settled by then)."""
            def compute(oo):
                tcp_pos, tcp_quat = self.tcp(oo)
                offset = np.asarray(oo["privileged"][f"{block}_pos"], float) - tcp_pos
                neg = np.empty(4)
                mujoco.mju_negQuat(neg, tcp_quat)
                yaw_in_tool = wrap_quarter_turn(yaw_of(oo["privileged"][f"{block}_quat"]) - yaw_of(tcp_quat))
                return _rotate_vec(neg, offset), yaw_in_tool
            return hold(o, "grip", compute)

        def placement(o):
            """Where the held block's centre goes (over the base's centre, frozen when first asked) and the
            tool orientation that turns the block to the base's yaw (modulo a quarter turn)."""
            def compute(oo):
                _, yaw_in_tool = grip(oo)
                base_pos = np.asarray(oo["privileged"][f"{base}_pos"], float)
                tcp_yaw = yaw_of(self.tcp(oo)[1])
                turn = wrap_quarter_turn(yaw_of(oo["privileged"][f"{base}_quat"]) - tcp_yaw - yaw_in_tool)
                return base_pos + place_jitter, down_quat_with_yaw(tcp_yaw + turn)
            return hold(o, "placement", compute)

        def carry(o):
            """Over the base at carry height, from the grip measured in the tool frame (the hand turns on
            the way, which moves the block around the tool centre)."""
            offset_local, _ = grip(o)
            spot, quat = placement(o)
            point = spot - _rotate_vec(quat, offset_local)
            return np.array([point[0], point[1], CARRY_Z]), quat

        def pre_place(o):
            """Over the base with the held block PRE_PLACE_GAP above it, from the grip measured in the carry."""
            offset_local, _ = grip(o)
            spot, quat = placement(o)
            return spot + np.array([0.0, 0.0, size + PRE_PLACE_GAP]) - _rotate_vec(quat, offset_local), quat

        def place(o):
            """The final descent by PRE_PLACE_GAP - PLACE_GAP, from the block's offset measured again when it
            starts (the arm is still there, so this also takes out any slip of the grip in the carry)."""
            offset = hold(o, "final_grip",
                          lambda oo: np.asarray(oo["privileged"][f"{block}_pos"], float) - self.tcp(oo)[0])
            spot, quat = placement(o)
            return spot + np.array([0.0, 0.0, size + PLACE_GAP]) - offset, quat

        def reached(target, tol):
            return lambda o, e: e.at_target(o, Phase("", target, 0.0, None), tol)

        def steady(key, condition):
            """Done once ``condition(o)`` has held for STEADY_STEPS steps in a row."""
            def done(o, e):
                key_ = f"{tag}/{key}"
                self.memory[key_] = self.memory.get(key_, 0) + 1 if condition(o) else 0
                return self.memory[key_] >= STEADY_STEPS
            return done

        def seated(o):
            """Over the spot, and the block sits on the base or the tool is at the release pose."""
            p = o["privileged"]
            error = place(o)[0] - self.tcp(o)[0]
            on_base = float(p[f"{block}_pos"][2] - p[f"{base}_pos"][2]) < size + SEATED_GAP
            return norm(error[:2]) < PLACE_TOL and (on_base or abs(error[2]) < PLACE_TOL)

        grasped = lambda o: hold(o, "closed", self.tcp)
        released = lambda o: hold(o, "released", self.tcp)
        over_base = lambda o: self.at_target(o, Phase("", pre_place, 0.0, None), PLACE_TOL)
        return [
            Phase(f"approach_{block}", at_height(grasp_pose, approach_z), PRESHAPE,
                  reached(at_height(grasp_pose, approach_z), APPROACH_TOL), max_steps=120),
            Phase(f"descend_{block}", grasp_pose, PRESHAPE, reached(grasp_pose, GRASP_TOL),
                  max_steps=60, speed=DESCEND_SPEED),
            Phase(f"preclose_{block}", grasped, PRECLOSE,
                  lambda o, e: e.gripper_settled(o, min_steps=PRECLOSE_MIN_STEPS), max_steps=20),
            Phase(f"close_{block}", grasped, CLOSE, lambda o, e: e.gripper_settled(o, min_steps=CLOSE_MIN_STEPS),
                  max_steps=40),
            Phase(f"lift_{block}", at_height(grasped, CARRY_Z), CLOSE, lambda o, e: e.tcp(o)[0][2] > CARRY_Z - HEIGHT_TOL,
                  max_steps=80, speed=LIFT_SPEED),
            Phase(f"carry_{block}", carry, CLOSE, reached(carry, APPROACH_TOL), max_steps=150, speed=CARRY_SPEED),
            Phase(f"lower_{block}", pre_place, CLOSE, steady("over_base", over_base), max_steps=80, speed=LOWER_SPEED),
            Phase(f"place_{block}", place, CLOSE, steady("seated", seated), max_steps=60, speed=PLACE_SPEED),
            Phase(f"release_{block}", released, OPEN, lambda o, e: e.gripper_closure(o) < RELEASED_CLOSURE,
                  max_steps=20),
            Phase(f"retreat_{block}", at_height(released, CARRY_Z), OPEN,
                  lambda o, e: e.tcp(o)[0][2] > CARRY_Z - HEIGHT_TOL, max_steps=60, speed=RETREAT_SPEED),
        ]
