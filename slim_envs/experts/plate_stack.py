"""Scripted expert for ``plate_stack``: carry plates one at a time onto the stack until all three are in it.

Reads ``privileged``: <plate>_pos for plate_a, plate_b, plate_c (origin at the bottom centre, axis +z)
and plate_nest_offset (how much higher a nested plate sits than the one under it).

Each plate is grasped ACROSS (the hand opens wider than the plate): tool pointing down over the plate's
centre, low, then the thumb and the two fingers close on opposite sides of the flared wall, which wedges
the rim into the curled fingertips. Over the stack the expert servos the carried plate's own position
(it sways a few mm in the grasp) onto the top plate's axis, lowers it until its bottom is just above its
nested height and lets go; the flared wall below funnels in what error is left.

The bottom of the stack is the bottom of the tallest stack already standing (at the start: the plate
with the shortest total distance to the other two, the least carrying); the nearer loose plate goes on
first. If a plate is dropped or does not end up nested, the expert opens, backs off and plans again
from what it sees (at most ``MAX_REPLANS`` times).
"""
from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from slim_envs.numerics import norm
from slim_envs.experts.base import CLOSE, OPEN, ScriptedExpert, down_quat_with_yaw, quat_axis, wrap_half_turn
from slim_envs.experts.phases import (
    Now, Phase, Pose, Round, after_steps, at_height, at_target, both, closure_below, drawn, gripper_settled, held,
    tcp, tcp_above,
)
from slim_envs.registry import register_expert

PLATES = ("plate_a", "plate_b", "plate_c")
APPROACH_Z = 0.10         # tool centre height over a plate before descending
CARRY_Z = 0.15
GRASP_Z = 0.007           # tool centre height above the plate's bottom for the across grasp
PINCH_OFFSET = -0.013     # the fingers close on a point 1.3 cm along the tool site's -y axis
HOVER_GAP = 0.03          # carried plate's bottom this far above its nested height while aligning over the stack
DROP_GAP = 0.010          # release with the carried plate's bottom this far above its nested height: lower,
                          # the fingertips (which reach below the carried plate's rim) land on the rim below
ALIGN_GAIN = 0.7          # fraction of the carried plate's horizontal error to the stack corrected per step
ALIGN_TOLERANCE = 0.002   # m: the nested walls leave ~2 mm play; the flare funnels in what is left
ALIGN_HEIGHT_TOLERANCE = 0.005
LIFT_SPEED = 0.4          # fractions of the maximum step: a jerk shakes the plate loose
CARRY_SPEED = 0.5
LOWER_SPEED = 0.3
DESCEND_SPEED = 0.6
CLOSE_MIN_STEPS = 12      # keep squeezing at least this long before lifting
SETTLE_STEPS = 6          # open hand still over the stack after releasing, so the plate drops in
LOST_CLOSURE = 0.75       # gripper closure above this while carrying: the fingers closed on nothing (a held
                          # plate stops them at ~0.5)
NESTED_XY = 0.01          # m: a plate this close to the axis of the one below ...
NESTED_DZ = 0.004         # ... and this close to one nesting step above it counts as stacked on it
MAX_REPLANS = 3
GRASP_JITTER = 0.003      # m, seeded noise on the grasp point (x, y)
DROP_JITTER = 0.002       # m, seeded noise on where the plate is released over the stack
YAW_JITTER = 0.15         # rad, seeded noise on the grasp yaw
APPROACH_Z_JITTER = 0.01  # m
HOLDING = ("lift", "carry", "hover", "lower")   # steps of a transfer during which the plate is in the hand
APPROACH_TOL = 0.012      # m, how close the approach over a plate must get
CARRY_TOL = 0.015         # m, ... and the carry over the stack
HEIGHT_TOL = 0.02         # m, the retreat and the back-off end this close below CARRY_Z
LIFT_HEIGHT_TOL = 0.015   # m, ... and the lift
OPEN_CLOSURE = 0.1        # the hand is fully open


def _xy(obs: dict, plate: str) -> np.ndarray:
    return np.asarray(obs["privileged"][f"{plate}_pos"], float)[:2]


def _z(obs: dict, plate: str) -> float:
    return float(obs["privileged"][f"{plate}_pos"][2])


def nested_on(obs: dict, upper: str, lower: str) -> bool:
    """``upper`` sits one nesting step above ``lower``, on its axis (from the privileged poses)."""
    step = float(obs["privileged"]["plate_nest_offset"][0])
    return bool(norm(_xy(obs, upper) - _xy(obs, lower)) < NESTED_XY
                and abs(_z(obs, upper) - _z(obs, lower) - step) < NESTED_DZ)


def tallest_stack(obs: dict) -> list[str]:
    """The plates of the tallest stack, bottom first (a single plate when none is nested on another)."""
    best: list[str] = []
    for order in itertools.permutations(PLATES):
        chain = [order[0]]
        for plate in order[1:]:
            if not nested_on(obs, plate, chain[-1]):
                break
            chain.append(plate)
        if len(chain) > len(best):
            best = chain
    return best


@dataclasses.dataclass(frozen=True)
class Draws:
    """One transfer's plates and values, drawn when it is planned (in the order ``PlateStackExpert._transfer``
    draws them)."""
    plate: str                # the plate carried
    below: str                # the top of the stack by then
    grasp_jitter: np.ndarray
    drop_jitter: np.ndarray
    approach_z: float
    quat: np.ndarray          # the tool's orientation for the whole transfer


def grasp_pose(now: Now) -> Pose:
    """Tool down over the plate's centre, GRASP_Z above its bottom, the pinch point on the centre."""
    v = now.values
    centre = np.asarray(now.priv[f"{v.plate}_pos"], float) + v.grasp_jitter
    point = centre - PINCH_OFFSET * quat_axis(v.quat, 1)   # the pinch point on the plate's centre
    return np.array([point[0], point[1], centre[2] + GRASP_Z]), v.quat


def _stack_xy(now: Now) -> np.ndarray:
    return _xy(now.obs, now.values.below) + now.values.drop_jitter


def over_stack(height):
    """Closed loop on the carried plate: move the tool by the plate's horizontal error to the stack (the
    plate sways a few mm in the grasp, so a frozen tool-to-plate offset is not enough), at ``height(now)``."""
    def target(now: Now) -> Pose:
        point = now.tcp()[0][:2] + ALIGN_GAIN * (_stack_xy(now) - _xy(now.obs, now.values.plate))
        return np.array([point[0], point[1], height(now)]), now.values.quat
    return target


def carry_height(now: Now) -> float:
    return CARRY_Z


def nested_z(now: Now) -> float:
    """Tool height that puts the carried plate's bottom at its nested height on the stack."""
    plate = now.values.plate
    tcp_above_plate = now.hold("tcp_above_plate", lambda n: n.tcp()[0][2] - _z(n.obs, plate))
    return _z(now.obs, now.values.below) + float(now.priv["plate_nest_offset"][0]) + tcp_above_plate


def above_nested(gap: float):
    """The tool height that puts the carried plate's bottom ``gap`` above its nested height."""
    return lambda now: nested_z(now) + gap


def aligned(now: Now) -> bool:
    """The carried plate is on the stack's axis and the tool at the phase's height."""
    return (norm(_stack_xy(now) - _xy(now.obs, now.values.plate)) < ALIGN_TOLERANCE
            and abs(now.tcp()[0][2] - now.target()[0][2]) < ALIGN_HEIGHT_TOLERANCE)


def checked(now: Now) -> bool:
    """Exit test of a transfer's last phase (always true): flag a plate that did not end up nested."""
    if not nested_on(now.obs, now.values.plate, now.values.below):
        now.expert.failed = True
    return True


def straight_up(now: Now) -> Pose:
    """From where the tool is, straight up to at least CARRY_Z."""
    pos, quat = now.tcp()
    return np.array([pos[0], pos[1], max(pos[2], CARRY_Z)]), quat


def replanned(now: Now) -> bool:
    """Exit test of the one-step "replan" phase (always true): append a fresh plan from the observation."""
    expert = now.expert
    expert.phases = expert.phases + expert.bind(now.obs)
    return True


GRASPED = held("grasp", grasp_pose)
RELEASED = held("release", tcp)

OVER_PLATE = at_height(grasp_pose, drawn("approach_z"))
OPENED = both(closure_below(OPEN_CLOSURE), after_steps(SETTLE_STEPS))   # and the plate has had time to drop in
CLEARED = tcp_above(CARRY_Z - HEIGHT_TOL)

TRANSFER = (
    #     name        target                               gripper exit test                             steps speed
    Phase("approach", OVER_PLATE,                          OPEN,  at_target(APPROACH_TOL),              120),
    Phase("descend",  grasp_pose,                          OPEN,  at_target(),                          60,  DESCEND_SPEED),
    Phase("close",    GRASPED,                             CLOSE, gripper_settled(CLOSE_MIN_STEPS),     40),
    Phase("lift",     at_height(GRASPED, CARRY_Z),         CLOSE, tcp_above(CARRY_Z - LIFT_HEIGHT_TOL), 80,  LIFT_SPEED),
    Phase("carry",    over_stack(carry_height),            CLOSE, at_target(CARRY_TOL),                 150, CARRY_SPEED),
    Phase("hover",    over_stack(above_nested(HOVER_GAP)), CLOSE, aligned,                              60,  LOWER_SPEED),
    Phase("lower",    over_stack(above_nested(DROP_GAP)),  CLOSE, aligned,                              40,  LOWER_SPEED),
    Phase("release",  RELEASED,                            OPEN,  OPENED,                               30),
    Phase("retreat",  at_height(RELEASED, CARRY_Z),        OPEN,  CLEARED,                              40),
    Phase("check",    RELEASED,                            OPEN,  checked,                              1),
)

BACK_OFF = (   # after a failure: open the hand, rise clear, and plan again from what is on the table
    Phase("back_off", held("back_off", straight_up), OPEN, CLEARED,   40),
    Phase("replan",   tcp,                           OPEN, replanned, 1),
)


@register_expert("plate_stack")
class PlateStackExpert(ScriptedExpert):
    task_id = "plate_stack"

    def reset(self, instruction: str, seed: int | None = None) -> None:
        super().reset(instruction, seed)
        self.replans = 0
        self.failed = False

    # ------------------------------------------------------------------ planning
    def plan(self, obs: dict) -> list[Round]:
        _, tcp_quat = self.tcp(obs)
        tcp_yaw = float(math.atan2(*quat_axis(tcp_quat, 0)[1::-1]))
        stack = tallest_stack(obs)
        if len(stack) == 1:   # nothing stacked yet: the least carrying
            stack = [min(PLATES, key=lambda n: sum(norm(_xy(obs, n) - _xy(obs, m)) for m in PLATES))]
        loose = sorted((n for n in PLATES if n not in stack),
                       key=lambda n: norm(_xy(obs, n) - _xy(obs, stack[0])))
        rounds: list[Round] = []
        top = stack[-1]
        for plate in loose:
            rounds.append(self._transfer(obs, plate, top, tcp_yaw))
            top = plate
        return rounds

    def _transfer(self, obs: dict, plate: str, below: str, tcp_yaw: float) -> Round:
        """The round that carries ``plate`` from where it lies onto ``below`` (the top of the stack by then)."""
        grasp_jitter = self.jitter(GRASP_JITTER) * np.array([1, 1, 0])
        drop_jitter = self.jitter(DROP_JITTER, 2)
        approach_z = APPROACH_Z + self.rng.uniform(-APPROACH_Z_JITTER, APPROACH_Z_JITTER)
        # Close along the perpendicular of the line to the nearest other plate, so the open fingers reach
        # away from it; turn the shorter way from the current tool yaw.
        nearest = min((n for n in PLATES if n != plate), key=lambda n: norm(_xy(obs, n) - _xy(obs, plate)))
        away = _xy(obs, nearest) - _xy(obs, plate)
        want = float(math.atan2(away[1], away[0])) + np.pi / 2 + self.rng.uniform(-YAW_JITTER, YAW_JITTER)
        quat = down_quat_with_yaw(tcp_yaw + wrap_half_turn(want - tcp_yaw))
        return Round(TRANSFER, Draws(plate, below, grasp_jitter, drop_jitter, approach_z, quat),
                     label=plate, memo=f"{self.replans}:{plate}:")

    # ------------------------------------------------------------------ watching for failures
    def act(self, observation: dict) -> np.ndarray:
        step = self.phase_name.split(":")[-1]
        if step in HOLDING and self.gripper_closure(observation) > LOST_CLOSURE:
            self.failed = True   # the fingers closed on nothing: the plate was dropped
        if self.failed and self.replans < MAX_REPLANS:
            # Back off, then plan again from what is on the table once the hand is clear.
            self.replans += 1
            self.phases = Round(BACK_OFF, None, memo=f"{self.replans}:").phases()
            self.phase_index = 0
            self.phase_steps = 0
        self.failed = False
        return super().act(observation)
