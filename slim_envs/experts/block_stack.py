"""Scripted expert for ``block_stack``: two pick-and-place rounds, red onto blue, then green onto red.

Each round: approach above the block with the fingers half closed, descend, close in two stages, lift,
carry over the lower block (turning the held block to the lower block's yaw, so the stack's faces line
up), lower to just above it and wait for the arm to stop swaying, measure the held block's offset from the
tool again, descend the last few millimetres, wait again, release, retreat upward.

Reads ``privileged``: <color>_pos, <color>_quat (cube centre, faces along the body axes), block_size,
stack_order (indices into ("red", "green", "blue"), bottom block first).
"""
from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from slim_envs.numerics import norm
from slim_envs.experts.base import CLOSE, OPEN, ScriptedExpert, down_quat_with_yaw, quat_axis, wrap_half_turn
from slim_envs.experts.phases import (
    Now, Phase, Pose, Round, at_height, at_target, closure_below, drawn, gripper_settled, held, steady, tcp,
    tcp_above,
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


@dataclasses.dataclass(frozen=True)
class Draws:
    """One pick-and-place round's blocks and values, drawn when the episode is planned, in this order."""
    block: str                # the block picked
    base: str                 # the block it is put on
    size: float               # the blocks' edge length
    grasp_jitter: np.ndarray
    place_jitter: np.ndarray
    approach_z: float


def grasp_yaw(now: Now, block: str) -> float:
    """Tool yaw that closes across two opposite faces of ``block``. Of the two face pairs, take the one whose
    closing axis points most across the direction to the nearest other block: the open fingers splay far
    out along the closing axis and would knock that block (or the stack) over. Each choice turns the hand
    the shorter way (a pinch is symmetric under a half turn)."""
    p = now.priv
    pos = np.asarray(p[f"{block}_pos"], float)
    tcp_yaw = yaw_of(now.tcp()[1])
    face_yaw = yaw_of(p[f"{block}_quat"])
    others = [np.asarray(p[f"{c}_pos"], float) for c in COLORS if c != block]
    nearest = min(others, key=lambda q: norm(q[:2] - pos[:2]))
    towards = math.atan2(nearest[1] - pos[1], nearest[0] - pos[0])
    candidates = [tcp_yaw + wrap_half_turn(face_yaw + k * np.pi / 2 - tcp_yaw) for k in (0, 1)]
    return min(candidates, key=lambda yaw: abs(math.cos(yaw - towards)))


def grasp_pose(now: Now) -> Pose:
    """Pinching the block's lower half across two faces (frozen when first asked)."""
    def compute(n: Now) -> Pose:
        v = n.values
        pos = np.asarray(n.priv[f"{v.block}_pos"], float)
        quat = down_quat_with_yaw(grasp_yaw(n, v.block))
        point = pos + v.grasp_jitter - PINCH_OFFSET * quat_axis(quat, 1) + np.array([0.0, 0.0, GRASP_DZ])
        return point, quat
    return now.hold("grasp", compute)


def grip(now: Now) -> tuple[np.ndarray, float]:
    """The held block's offset and yaw in the tool frame, measured once when the carry starts (the grasp
    has settled by then)."""
    def compute(n: Now) -> tuple[np.ndarray, float]:
        block = n.values.block
        tcp_pos, tcp_quat = n.tcp()
        offset = np.asarray(n.priv[f"{block}_pos"], float) - tcp_pos
        neg = np.empty(4)
        mujoco.mju_negQuat(neg, tcp_quat)
        yaw_in_tool = wrap_quarter_turn(yaw_of(n.priv[f"{block}_quat"]) - yaw_of(tcp_quat))
        return _rotate_vec(neg, offset), yaw_in_tool
    return now.hold("grip", compute)


def placement(now: Now) -> Pose:
    """Where the held block's centre goes (over the base's centre, frozen when first asked) and the tool
    orientation that turns the block to the base's yaw (modulo a quarter turn)."""
    def compute(n: Now) -> Pose:
        _, yaw_in_tool = grip(n)
        base = n.values.base
        base_pos = np.asarray(n.priv[f"{base}_pos"], float)
        tcp_yaw = yaw_of(n.tcp()[1])
        turn = wrap_quarter_turn(yaw_of(n.priv[f"{base}_quat"]) - tcp_yaw - yaw_in_tool)
        return base_pos + n.values.place_jitter, down_quat_with_yaw(tcp_yaw + turn)
    return now.hold("placement", compute)


def carry_pose(now: Now) -> Pose:
    """Over the base at carry height, from the grip measured in the tool frame (the hand turns on the way,
    which moves the block around the tool centre)."""
    offset_local, _ = grip(now)
    spot, quat = placement(now)
    point = spot - _rotate_vec(quat, offset_local)
    return np.array([point[0], point[1], CARRY_Z]), quat


def pre_place_pose(now: Now) -> Pose:
    """Over the base with the held block PRE_PLACE_GAP above it, from the grip measured in the carry."""
    offset_local, _ = grip(now)
    spot, quat = placement(now)
    return spot + np.array([0.0, 0.0, now.values.size + PRE_PLACE_GAP]) - _rotate_vec(quat, offset_local), quat


def place_pose(now: Now) -> Pose:
    """The final descent by PRE_PLACE_GAP - PLACE_GAP, from the block's offset measured again when it starts
    (the arm is still there, so this also takes out any slip of the grip in the carry)."""
    block = now.values.block
    offset = now.hold("final_grip", lambda n: np.asarray(n.priv[f"{block}_pos"], float) - n.tcp()[0])
    spot, quat = placement(now)
    return spot + np.array([0.0, 0.0, now.values.size + PLACE_GAP]) - offset, quat


def seated(now: Now) -> bool:
    """Over the spot, and the block sits on the base or the tool is at the release pose."""
    p, v = now.priv, now.values
    error = place_pose(now)[0] - now.tcp()[0]
    on_base = float(p[f"{v.block}_pos"][2] - p[f"{v.base}_pos"][2]) < v.size + SEATED_GAP
    return norm(error[:2]) < PLACE_TOL and (on_base or abs(error[2]) < PLACE_TOL)


GRASPED = held("closed", tcp)
RELEASED = held("released", tcp)

OVER_BLOCK = at_height(grasp_pose, drawn("approach_z"))
LIFTED = tcp_above(CARRY_Z - HEIGHT_TOL)
STEADY_OVER_BASE = steady("over_base", at_target(PLACE_TOL), STEADY_STEPS)
STEADY_SEATED = steady("seated", seated, STEADY_STEPS)

PICK_AND_PLACE = (
    #     name        target                        gripper   exit test                            steps speed
    Phase("approach", OVER_BLOCK,                   PRESHAPE, at_target(APPROACH_TOL),             120),
    Phase("descend",  grasp_pose,                   PRESHAPE, at_target(GRASP_TOL),                60,  DESCEND_SPEED),
    Phase("preclose", GRASPED,                      PRECLOSE, gripper_settled(PRECLOSE_MIN_STEPS), 20),
    Phase("close",    GRASPED,                      CLOSE,    gripper_settled(CLOSE_MIN_STEPS),    40),
    Phase("lift",     at_height(GRASPED, CARRY_Z),  CLOSE,    LIFTED,                              80,  LIFT_SPEED),
    Phase("carry",    carry_pose,                   CLOSE,    at_target(APPROACH_TOL),             150, CARRY_SPEED),
    Phase("lower",    pre_place_pose,               CLOSE,    STEADY_OVER_BASE,                    80,  LOWER_SPEED),
    Phase("place",    place_pose,                   CLOSE,    STEADY_SEATED,                       60,  PLACE_SPEED),
    Phase("release",  RELEASED,                     OPEN,     closure_below(RELEASED_CLOSURE),     20),
    Phase("retreat",  at_height(RELEASED, CARRY_Z), OPEN,     LIFTED,                              60,  RETREAT_SPEED),
)


@register_expert("block_stack")
class BlockStackExpert(ScriptedExpert):
    task_id = "block_stack"

    def plan(self, obs: dict) -> list[Round]:
        """One round per block put on the stack, bottom first; each freezes its targets under its own keys."""
        p = obs["privileged"]
        order = [COLORS[int(i)] for i in p["stack_order"]]
        size = float(p["block_size"][0])
        return [Round(PICK_AND_PLACE, Draws(
            block=upper, base=lower, size=size,
            grasp_jitter=self.jitter(GRASP_JITTER) * np.array([1, 1, 0]),
            place_jitter=self.jitter(PLACE_JITTER) * np.array([1, 1, 0]),
            approach_z=APPROACH_Z + self.rng.uniform(-APPROACH_Z_JITTER, APPROACH_Z_JITTER)),
            label=upper, memo=f"{upper}_on_{lower}/")
            for lower, upper in zip(order[:-1], order[1:])]
