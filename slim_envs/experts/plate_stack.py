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

import math

import itertools

import numpy as np

from slim_envs.numerics import norm
from slim_envs.experts.base import (
    CLOSE, OPEN, Phase, ScriptedExpert, at_height, down_quat_with_yaw, quat_axis, wrap_half_turn,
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


@register_expert("plate_stack")
class PlateStackExpert(ScriptedExpert):
    task_id = "plate_stack"

    def reset(self, instruction: str, seed: int | None = None) -> None:
        super().reset(instruction, seed)
        self.replans = 0
        self._failed = False

    # ------------------------------------------------------------------ planning
    def plan(self, obs: dict) -> list[Phase]:
        _, tcp_quat = self.tcp(obs)
        tcp_yaw = float(math.atan2(*quat_axis(tcp_quat, 0)[1::-1]))
        stack = tallest_stack(obs)
        if len(stack) == 1:   # nothing stacked yet: the least carrying
            stack = [min(PLATES, key=lambda n: sum(norm(_xy(obs, n) - _xy(obs, m)) for m in PLATES))]
        loose = sorted((n for n in PLATES if n not in stack),
                       key=lambda n: norm(_xy(obs, n) - _xy(obs, stack[0])))
        phases: list[Phase] = []
        top = stack[-1]
        for plate in loose:
            phases += self._transfer(obs, plate, top, tcp_yaw)
            top = plate
        return phases

    def _transfer(self, obs: dict, plate: str, below: str, tcp_yaw: float) -> list[Phase]:
        """Phases that carry ``plate`` from where it lies onto ``below`` (the top of the stack by then)."""
        key = f"{plate}:"
        memo = f"{self.replans}:{plate}:"
        grasp_jitter = self.jitter(GRASP_JITTER) * np.array([1, 1, 0])
        drop_jitter = self.jitter(DROP_JITTER, 2)
        approach_z = APPROACH_Z + self.rng.uniform(-APPROACH_Z_JITTER, APPROACH_Z_JITTER)
        # Close along the perpendicular of the line to the nearest other plate, so the open fingers reach
        # away from it; turn the shorter way from the current tool yaw.
        nearest = min((n for n in PLATES if n != plate), key=lambda n: norm(_xy(obs, n) - _xy(obs, plate)))
        away = _xy(obs, nearest) - _xy(obs, plate)
        want = float(math.atan2(away[1], away[0])) + np.pi / 2 + self.rng.uniform(-YAW_JITTER, YAW_JITTER)
        quat = down_quat_with_yaw(tcp_yaw + wrap_half_turn(want - tcp_yaw))

        def hold(o, name, fn):
            return self.hold(o, memo + name, fn)

        def grasp_pose(o):
            centre = np.asarray(o["privileged"][f"{plate}_pos"], float) + grasp_jitter
            point = centre - PINCH_OFFSET * quat_axis(quat, 1)   # the pinch point on the plate's centre
            return np.array([point[0], point[1], centre[2] + GRASP_Z]), quat


        def stack_xy(o) -> np.ndarray:
            return _xy(o, below) + drop_jitter

        def over_stack(z_of):
            """Closed loop on the carried plate: move the tool by the plate's horizontal error to the stack
            (the plate sways a few mm in the grasp, so a frozen tool-to-plate offset is not enough)."""
            def target(o):
                point = self.tcp(o)[0][:2] + ALIGN_GAIN * (stack_xy(o) - _xy(o, plate))
                return np.array([point[0], point[1], z_of(o)]), quat
            return target

        def nested_z(o) -> float:
            """Tool height that puts the carried plate's bottom at its nested height on the stack."""
            tcp_above_plate = hold(o, "tcp_above_plate", lambda oo: self.tcp(oo)[0][2] - _z(oo, plate))
            return _z(o, below) + float(o["privileged"]["plate_nest_offset"][0]) + tcp_above_plate

        def aligned(o, e) -> bool:
            return (norm(stack_xy(o) - _xy(o, plate)) < ALIGN_TOLERANCE
                    and abs(e.tcp(o)[0][2] - e.phases[e.phase_index].target(o)[0][2]) < ALIGN_HEIGHT_TOLERANCE)

        def reached(tol):
            return lambda o, e: e.at_target(o, e.phases[e.phase_index], tol)

        grasped = lambda o: hold(o, "grasp", grasp_pose)
        released = lambda o: hold(o, "release", self.tcp)
        return [
            Phase(key + "approach", at_height(grasp_pose, approach_z), OPEN, reached(0.012), max_steps=120),
            Phase(key + "descend", grasp_pose, OPEN, reached(None), max_steps=60, speed=DESCEND_SPEED),
            Phase(key + "close", grasped, CLOSE, lambda o, e: e.gripper_settled(o, min_steps=CLOSE_MIN_STEPS),
                  max_steps=40),
            Phase(key + "lift", at_height(grasped, CARRY_Z), CLOSE, lambda o, e: e.tcp(o)[0][2] > CARRY_Z - 0.015,
                  max_steps=80, speed=LIFT_SPEED),
            Phase(key + "carry", over_stack(lambda o: CARRY_Z), CLOSE, reached(0.015), max_steps=150,
                  speed=CARRY_SPEED),
            Phase(key + "hover", over_stack(lambda o: nested_z(o) + HOVER_GAP), CLOSE, aligned, max_steps=60,
                  speed=LOWER_SPEED),
            Phase(key + "lower", over_stack(lambda o: nested_z(o) + DROP_GAP), CLOSE, aligned, max_steps=40,
                  speed=LOWER_SPEED),
            Phase(key + "release", released, OPEN,
                  lambda o, e: e.gripper_closure(o) < 0.1 and e.phase_steps >= SETTLE_STEPS, max_steps=30),
            Phase(key + "retreat", at_height(released, CARRY_Z), OPEN, lambda o, e: e.tcp(o)[0][2] > CARRY_Z - 0.02,
                  max_steps=40),
            Phase(key + "check", released, OPEN, lambda o, e: e._check(o, plate, below), max_steps=1),
        ]

    def _back_off(self) -> list[Phase]:
        """Open the hand and rise straight up from wherever it is."""
        def up(o):
            key = f"{self.replans}:back_off"
            if key not in self.memory:
                pos, quat = self.tcp(o)
                self.memory[key] = (np.array([pos[0], pos[1], max(pos[2], CARRY_Z)]), quat)
            return self.memory[key]
        return [Phase("back_off", up, OPEN, lambda o, e: e.tcp(o)[0][2] > CARRY_Z - 0.02, max_steps=40)]

    # ------------------------------------------------------------------ watching for failures
    def _check(self, obs: dict, plate: str, below: str) -> bool:
        """Done-condition of a transfer's last phase: flag a plate that did not end up nested."""
        if not nested_on(obs, plate, below):
            self._failed = True
        return True

    def act(self, observation: dict) -> np.ndarray:
        step = self.phase_name.split(":")[-1]
        if step in HOLDING and self.gripper_closure(observation) > LOST_CLOSURE:
            self._failed = True   # the fingers closed on nothing: the plate was dropped
        if self._failed and self.replans < MAX_REPLANS:
            # Back off, then plan again from what is on the table once the hand is clear.
            self.replans += 1
            self.phases = self._back_off() + [Phase("replan", self.tcp, OPEN, lambda o, e: e._replan(o), max_steps=1)]
            self.phase_index = 0
            self.phase_steps = 0
        self._failed = False
        return super().act(observation)

    def _replan(self, obs: dict) -> bool:
        """Done-condition of the one-step "replan" phase: append a fresh plan from the observation."""
        self.phases = self.phases + self.plan(obs)
        return True
