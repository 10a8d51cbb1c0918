"""Scripted expert for ``wipe_board``: grasp the eraser by its handle, lift it, press it on the board and
sweep a boustrophedon path over the marks, then chase any mark left over.

Reads ``privileged``: eraser_pos, eraser_quat (origin at the felt face centre, long axis body +x, handle
3 cm across body y), mark_pos, mark_present, erased_fraction, board_surface_z, felt_half.

The sweep runs in the eraser's own axes, so the wrist never turns after the grasp: rows are bands of the
felt's length (its long axis u) and the felt moves across them along its short axis v, which is also the
pinch axis, so the felt's drag cannot pivot the eraser in the fingers.
"""
from __future__ import annotations

import math

import numpy as np

from slim_envs.numerics import dot, norm, row_dots, row_norms
from slim_envs.experts.base import (
    CLOSE, OPEN, Phase, ScriptedExpert, at_height, down_quat_with_yaw, quat_axis, raised, wrap_half_turn,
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


@register_expert("wipe_board")
class WipeBoardExpert(ScriptedExpert):
    task_id = "wipe_board"

    def plan(self, obs: dict) -> list[Phase]:
        _, tcp_quat = self.tcp(obs)
        tcp_yaw = math.atan2(*quat_axis(tcp_quat, 0)[1::-1])
        grasp_jitter = self.rng.uniform(-GRASP_JITTER, GRASP_JITTER)
        approach_z = APPROACH_Z + self.rng.uniform(-APPROACH_JITTER, APPROACH_JITTER)

        hold = self.hold

        def grasp_pose(o):
            def pose(oo):
                p = oo["privileged"]
                long_axis = quat_axis(p["eraser_quat"], 0)
                want = math.atan2(long_axis[1], long_axis[0]) + np.pi / 2      # close across the handle
                quat = down_quat_with_yaw(tcp_yaw + wrap_half_turn(want - tcp_yaw))
                point = np.asarray(p["eraser_pos"], float) + grasp_jitter * long_axis
                point = point - PINCH_OFFSET * quat_axis(quat, 1)
                return point + np.array([0.0, 0.0, GRASP_HEIGHT]), quat
            return hold(o, "grasp", pose)



        def felt_offset(o):
            """Tool centre minus felt centre, frozen once the eraser is lifted (it is fixed in the hand)."""
            return hold(o, "felt_offset", lambda oo: self.tcp(oo)[0] - np.asarray(oo["privileged"]["eraser_pos"], float))

        def sweep_path(o):
            return hold(o, "path", self._boustrophedon)

        def felt_target(o, xy, dz):
            """Tool pose that puts the felt centre at ``xy``, ``dz`` above the board face."""
            surface = float(o["privileged"]["board_surface_z"][0])
            point = np.array([xy[0], xy[1], surface + dz]) + felt_offset(o)
            return point, grasp_pose(o)[1]

        def hover(o):
            return felt_target(o, sweep_path(o)[0], HOVER_DZ)

        def press(o):
            return felt_target(o, sweep_path(o)[0], -PRESS_DEPTH)

        def felt_down(o, e):
            p = o["privileged"]
            return float(p["eraser_pos"][2]) < float(p["board_surface_z"][0]) + CONTACT_TOL

        def felt_xy(o):
            return np.asarray(o["privileged"]["eraser_pos"], float)[:2]

        def sweep(o):
            path = sweep_path(o)
            k = self.memory.setdefault("waypoint", 0)
            while k < len(path) - 1 and norm(felt_xy(o) - path[k]) < WAYPOINT_TOL:
                k += 1
            self.memory["waypoint"] = k
            return felt_target(o, path[k], -PRESS_DEPTH)

        def swept(o, e):
            path = sweep_path(o)
            last = self.memory.get("waypoint", 0) >= len(path) - 1
            return wiped(o, e) or (last and norm(felt_xy(o) - path[-1]) < WAYPOINT_TOL)

        def chase(o):
            """Felt onto the remaining mark nearest to it."""
            p = o["privileged"]
            left = np.flatnonzero(np.asarray(p["mark_present"]) > 0.5)
            if left.size == 0:
                return felt_target(o, felt_xy(o), -PRESS_DEPTH)
            marks = np.asarray(p["mark_pos"], float)[left, :2]
            nearest = marks[np.argmin(row_norms(marks - felt_xy(o)))]
            return felt_target(o, nearest, -PRESS_DEPTH)

        def wiped(o, e):
            return float(o["privileged"]["erased_fraction"][0]) >= DONE_FRACTION

        grasped = lambda o: hold(o, "grasped", self.tcp)
        return [
            Phase("approach", at_height(grasp_pose, approach_z), OPEN,
                  lambda o, e: e.at_target(o, e.phases[0], 0.015), max_steps=120),
            Phase("descend", raised(grasp_pose, SLOW_DZ), OPEN, lambda o, e: e.at_target(o, e.phases[1], 0.01),
                  max_steps=60, speed=0.6),
            Phase("settle", grasp_pose, OPEN, lambda o, e: e.at_target(o, e.phases[2], 0.004), max_steps=40,
                  speed=SETTLE_SPEED),
            Phase("close", grasp_pose, CLOSE, lambda o, e: e.gripper_settled(o, min_steps=CLOSE_MIN_STEPS), max_steps=40),
            Phase("lift", at_height(grasped, CARRY_Z), CLOSE, lambda o, e: e.tcp(o)[0][2] > CARRY_Z - 0.02,
                  max_steps=80, speed=LIFT_SPEED),
            Phase("to_board", hover, CLOSE, lambda o, e: e.at_target(o, e.phases[5], 0.01), max_steps=150,
                  speed=CARRY_SPEED),
            Phase("press", press, CLOSE, felt_down, max_steps=60, speed=PRESS_SPEED),
            Phase("sweep", sweep, CLOSE, swept, max_steps=SWEEP_MAX_STEPS, speed=SWEEP_SPEED),
            Phase("chase", chase, CLOSE, wiped, max_steps=CHASE_MAX_STEPS, speed=SWEEP_SPEED),
        ]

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

    def _boustrophedon(self, obs: dict) -> list[np.ndarray]:
        """Felt-centre waypoints (world xy) covering the present marks: rows along the felt's short axis v,
        stacked along its long axis u, alternating direction."""
        p = obs["privileged"]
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
                path.append(cu * u + cv * v + self.jitter(WAYPOINT_JITTER, 2))
        return path
