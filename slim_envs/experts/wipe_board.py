"""Scripted expert for ``wipe_board``: grasp the eraser by its handle, lift it, press it on the board and
sweep a boustrophedon path over the marks, then chase any mark left over.

Reads ``privileged``: eraser_pos, eraser_quat (origin at the felt face centre, long axis body +x, handle
3 cm across body y), mark_pos, mark_present, erased_fraction, board_surface_z, felt_half.

The sweep runs in the eraser's own axes, so the wrist never turns after the grasp: rows are bands of the
felt's length (its long axis u) and the felt moves across them along its short axis v, which is also the
pinch axis, so the felt's drag cannot pivot the eraser in the fingers.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from slim_envs.numerics import dot, norm, row_dots, row_norms
from slim_envs.experts.base import CLOSE, OPEN, ScriptedExpert, down_quat_with_yaw, quat_axis, wrap_half_turn
from slim_envs.experts.phases import (
    Now, Phase, Pose, Round, at_height, at_target, drawn, gripper_settled, held, raised, tcp, tcp_above,
)
from slim_envs.registry import register_expert

APPROACH_Z = 0.12
APPROACH_JITTER = 0.015   # m, seeded noise on the approach height
CARRY_Z = 0.10            # tool centre height for the lift and the move to the board
GRASP_HEIGHT = 0.018      # tool centre above the felt face for the grasp: the handle's foot (it spans
                          # 0.018-0.030); the fingertips then pinch the whole handle height (30/30 trials;
                          # with prop.json's grasp_z, 0.012, 9 of 10 episodes succeeded)
PINCH_OFFSET = -0.013     # the fingers close on a point 1.3 cm along the tool site's -y axis
GRASP_JITTER = 0.003      # m, seeded noise on the grasp point along the handle
SLOW_DZ = 0.03            # the last part of the descent (m) is slow, so the hand does not overshoot into the table
SETTLE_SPEED = 0.25
CLOSE_MIN_STEPS = 10
LIFT_SPEED = 0.4          # fraction of the maximum step while lifting (a jerk shakes the eraser loose)
CARRY_SPEED = 0.6
HOVER_DZ = 0.03           # felt this far above the board before the press
PRESS_DEPTH = 0.002       # command the felt this far below the board face so it stays pressed on it
PRESS_SPEED = 0.3
SWEEP_SPEED = 0.35
ROW_OVERLAP = 0.025       # m: neighbouring rows overlap by this much along the felt's length
EDGE_MARGIN = 0.01        # m: the outer rows reach this far past the outermost marks
SWEEP_OVERSHOOT = 0.01    # m past the marks' extent at each end of a row
WAYPOINT_JITTER = 0.003   # m, seeded noise on each sweep waypoint (x, y)
WAYPOINT_TOL = 0.012      # m: a sweep waypoint is reached when the felt centre is this close (xy)
CONTACT_TOL = 0.003       # m: the felt counts as down when it is this close to the board face
DONE_FRACTION = 0.98      # stop chasing marks once this fraction is erased (the task needs 0.9)
LOST_DISTANCE = 0.02      # m: the felt this far from where the grasp holds it means the eraser was dropped
EMPTY_CLOSURE = 0.95      # gripper closure above this means the fingers closed on nothing (the handle stops
                          # them near 0.87)
CARRYING_PHASES = ("to_board", "press", "sweep", "chase")
SWEEP_MAX_STEPS = 500
CHASE_MAX_STEPS = 150
DESCEND_SPEED = 0.6
APPROACH_TOL = 0.015      # m, "close enough" for the approach over the eraser
DESCEND_TOL = 0.01        # m, ... the fast part of the descent and the move over the board
SETTLE_TOL = 0.004        # m, ... and the slow last part of the descent (the pinch height matters)
HEIGHT_TOL = 0.02         # m, the lift ends this close below CARRY_Z


@dataclasses.dataclass(frozen=True)
class Draws:
    """One episode's values, drawn at its first observation in this order."""
    tcp_yaw: float            # the tool's yaw at the start: every turn of the wrist is the shorter one from it
    grasp_jitter: float       # m along the handle
    approach_z: float


def grasp_pose(now: Now) -> Pose:
    """Pinching the handle's foot across it (frozen when first asked)."""
    def pose(n: Now) -> Pose:
        p, tcp_yaw = n.priv, n.values.tcp_yaw
        long_axis = quat_axis(p["eraser_quat"], 0)
        want = math.atan2(long_axis[1], long_axis[0]) + np.pi / 2      # close across the handle
        quat = down_quat_with_yaw(tcp_yaw + wrap_half_turn(want - tcp_yaw))
        point = np.asarray(p["eraser_pos"], float) + n.values.grasp_jitter * long_axis
        point = point - PINCH_OFFSET * quat_axis(quat, 1)
        return point + np.array([0.0, 0.0, GRASP_HEIGHT]), quat
    return now.hold("grasp", pose)


def felt_offset(now: Now) -> np.ndarray:
    """Tool centre minus felt centre, frozen once the eraser is lifted (it is fixed in the hand)."""
    return now.hold("felt_offset", lambda n: n.tcp()[0] - np.asarray(n.priv["eraser_pos"], float))


def sweep_path(now: Now) -> list[np.ndarray]:
    return now.hold("path", boustrophedon)


def felt_target(now: Now, xy: np.ndarray, dz: float) -> Pose:
    """Tool pose that puts the felt centre at ``xy``, ``dz`` above the board face."""
    surface = float(now.priv["board_surface_z"][0])
    point = np.array([xy[0], xy[1], surface + dz]) + felt_offset(now)
    return point, grasp_pose(now)[1]


def felt_xy(now: Now) -> np.ndarray:
    return np.asarray(now.priv["eraser_pos"], float)[:2]


def hover(now: Now) -> Pose:
    return felt_target(now, sweep_path(now)[0], HOVER_DZ)


def press(now: Now) -> Pose:
    return felt_target(now, sweep_path(now)[0], -PRESS_DEPTH)


def felt_down(now: Now) -> bool:
    p = now.priv
    return float(p["eraser_pos"][2]) < float(p["board_surface_z"][0]) + CONTACT_TOL


def sweep(now: Now) -> Pose:
    """The felt pressed onto the first waypoint it has not reached yet (it advances when reached)."""
    path, memory = sweep_path(now), now.expert.memory
    k = memory.setdefault("waypoint", 0)
    while k < len(path) - 1 and norm(felt_xy(now) - path[k]) < WAYPOINT_TOL:
        k += 1
    memory["waypoint"] = k
    return felt_target(now, path[k], -PRESS_DEPTH)


def wiped(now: Now) -> bool:
    return float(now.priv["erased_fraction"][0]) >= DONE_FRACTION


def swept(now: Now) -> bool:
    """Wiped, or the felt is at the path's last waypoint."""
    path = sweep_path(now)
    last = now.expert.memory.get("waypoint", 0) >= len(path) - 1
    return wiped(now) or (last and norm(felt_xy(now) - path[-1]) < WAYPOINT_TOL)


def chase(now: Now) -> Pose:
    """Felt onto the remaining mark nearest to it."""
    p = now.priv
    left = np.flatnonzero(np.asarray(p["mark_present"]) > 0.5)
    if left.size == 0:
        return felt_target(now, felt_xy(now), -PRESS_DEPTH)
    marks = np.asarray(p["mark_pos"], float)[left, :2]
    nearest = marks[np.argmin(row_norms(marks - felt_xy(now)))]
    return felt_target(now, nearest, -PRESS_DEPTH)


GRASPED = held("grasped", tcp)

OVER_ERASER = at_height(grasp_pose, drawn("approach_z"))

PLAN = (
    #     name        target                       gripper exit test                         steps            speed
    Phase("approach", OVER_ERASER,                 OPEN,  at_target(APPROACH_TOL),          120),
    Phase("descend",  raised(grasp_pose, SLOW_DZ), OPEN,  at_target(DESCEND_TOL),           60,              DESCEND_SPEED),
    Phase("settle",   grasp_pose,                  OPEN,  at_target(SETTLE_TOL),            40,              SETTLE_SPEED),
    Phase("close",    grasp_pose,                  CLOSE, gripper_settled(CLOSE_MIN_STEPS), 40),
    Phase("lift",     at_height(GRASPED, CARRY_Z), CLOSE, tcp_above(CARRY_Z - HEIGHT_TOL),  80,              LIFT_SPEED),
    Phase("to_board", hover,                       CLOSE, at_target(DESCEND_TOL),           150,             CARRY_SPEED),
    Phase("press",    press,                       CLOSE, felt_down,                        60,              PRESS_SPEED),
    Phase("sweep",    sweep,                       CLOSE, swept,                            SWEEP_MAX_STEPS, SWEEP_SPEED),
    Phase("chase",    chase,                       CLOSE, wiped,                            CHASE_MAX_STEPS, SWEEP_SPEED),
)


@register_expert("wipe_board")
class WipeBoardExpert(ScriptedExpert):
    task_id = "wipe_board"

    def plan(self, obs: dict) -> list[Round]:
        _, tcp_quat = self.tcp(obs)
        return [Round(PLAN, Draws(
            tcp_yaw=math.atan2(*quat_axis(tcp_quat, 0)[1::-1]),
            grasp_jitter=self.rng.uniform(-GRASP_JITTER, GRASP_JITTER),
            approach_z=APPROACH_Z + self.rng.uniform(-APPROACH_JITTER, APPROACH_JITTER)))]

    def act(self, observation: dict) -> np.ndarray:
        if self._lost_eraser(observation):
            # Start over from the approach: plan() runs again on this observation.
            self.phases, self.phase_index, self.phase_steps, self.memory = [], 0, 0, {}
        return super().act(observation)

    def _lost_eraser(self, obs: dict) -> bool:
        """The eraser has left the hand since the lift: it is away from where the grasp holds it, or the
        fingers closed on nothing."""
        if self.phase_name not in CARRYING_PHASES or "felt_offset" not in self.memory:
            return False
        held_at = self.tcp(obs)[0] - self.memory["felt_offset"]
        away = norm(np.asarray(obs["privileged"]["eraser_pos"], float) - held_at) > LOST_DISTANCE
        return bool(away or self.gripper_closure(obs) > EMPTY_CLOSURE)


def boustrophedon(now: Now) -> list[np.ndarray]:
    """Felt-centre waypoints (world xy) covering the present marks: rows along the felt's short axis v,
    stacked along its long axis u, alternating direction; each waypoint carries seeded noise."""
    p = now.priv
    u = quat_axis(p["eraser_quat"], 0)[:2]
    u = u / norm(u)
    v = np.array([-u[1], u[0]])
    marks = np.asarray(p["mark_pos"], float)[np.asarray(p["mark_present"]) > 0.5, :2]
    half_u, _ = np.asarray(p["felt_half"], float)
    mu, mv = row_dots(marks, u), row_dots(marks, v)
    band = 2 * half_u - ROW_OVERLAP
    # Rows centred on the marks, ``band`` apart, each covering 2 * half_u: enough of them that the
    # outer rows reach EDGE_MARGIN past the outermost marks.
    spare = mu.max() - mu.min() + 2 * EDGE_MARGIN - 2 * half_u
    n_rows = 1 + max(0, int(np.ceil(spare / band)))
    centres_u = (mu.min() + mu.max()) / 2 + (np.arange(n_rows) - (n_rows - 1) / 2) * band
    ends_v = (mv.min() - SWEEP_OVERSHOOT, mv.max() + SWEEP_OVERSHOOT)
    # Start from the end nearer the eraser, so the first row begins where the felt arrives.
    start = np.asarray(p["eraser_pos"], float)[:2]
    if abs(dot(start, v) - ends_v[1]) < abs(dot(start, v) - ends_v[0]):
        ends_v = ends_v[::-1]
    if abs(dot(start, u) - centres_u[-1]) < abs(dot(start, u) - centres_u[0]):
        centres_u = centres_u[::-1]
    path = []
    for row, cu in enumerate(centres_u):
        for cv in (ends_v if row % 2 == 0 else ends_v[::-1]):
            path.append(cu * u + cv * v + now.expert.jitter(WAYPOINT_JITTER, 2))
    return path
