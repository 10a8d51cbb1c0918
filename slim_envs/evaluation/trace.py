"""How an episode went, from the privileged trace: secondary metrics and one failure label (never ranked).

``EpisodeTrace`` watches an episode step by step (``observe`` after each ``env.step``) and reads only
simulator facts (the tool centre, contacts, joint positions, the task's flags), so the same numbers come
from a live evaluation and from a replay of its action logs (``leaderboard rescore``).

Metrics (``summary()["metrics"]``):
- ``path_length_m``: distance travelled by the tool centre;
- ``rms_jerk``: root mean square of the tool centre's jerk (third difference of its position over the
  control period cubed, m/s^3): how smooth the motion is;
- ``gripper_switches``: times the gripper command changed sign (open <-> close);
- ``collateral_contact_steps``: control steps at which the robot touched an object it is not there to move
  (a distractor, the toaster body, the bowl, the board, a goal plate...); ``table_contact_steps`` the same
  for the table top;
- ``max_contact_force_n``: the largest normal force of any contact of the robot (N);
- ``joint_limit_steps``: control steps with an arm joint within ``JOINT_LIMIT_MARGIN`` of a limit;
- ``first_reach_step`` / ``first_grasp_step``: the first control step at which the robot touched an object
  to move or had the tool centre within ``REACH_DISTANCE`` of its origin / pinched one by two fingers
  (None: never; a grasp is a reach);
  ``ever_near_goal``: whether ``task.near_goal`` held at some step (the milestones' own steps are in the
  record's ``milestones``).

Failure label (``summary()["failure"]``), one of ``FAILURE_LABELS``, decided in this order from the trace:
- ``success``: the full milestone;
- ``policy_error``: the episode ended on a policy error;
- ``undid_milestone``: a resting-state milestone (a non-final one held for several steps: a block or a
  plate stacked) was verified but no longer holds at the end (the stack was knocked over);
- ``timed_out_near_goal``: at the horizon an object is still in the hand and the task's ``near_goal`` holds
  (over the bowl, over the plate, half the board wiped...): it did not let go / finish in time;
- ``timed_out_holding``: at the horizon an object is in the hand away from the goal;
- ``never_reached``: the tool centre never came within ``REACH_DISTANCE`` of an object to move;
- ``reached_no_grasp``: it came close but never pinched one;
- ``placed_short``: it grasped, let go, and the object ended near the goal but not in it;
- ``grasped_then_dropped``: it grasped, and the object ended away from the goal, not in the hand.
"""
from __future__ import annotations

import math

import numpy as np

from slim_envs.numerics import norm, row_norms
from slim_envs.spec import CONTROL_DT

FAILURE_LABELS = ("success", "policy_error", "undid_milestone", "timed_out_near_goal", "timed_out_holding",
                  "never_reached", "reached_no_grasp", "placed_short", "grasped_then_dropped")
#: funnel stages of a task, in order: the share of trials that got at least this far
FUNNEL = ("reached", "grasped", "near_goal", "finished")
REACH_DISTANCE = 0.05          # m: tool centre to an object's origin; the open hand spans ~10 cm
JOINT_LIMIT_MARGIN = math.radians(1.0)


class EpisodeTrace:
    """Collects the privileged facts of one episode; ``observe(action)`` after every step."""

    def __init__(self, env):
        self.env = env
        task, physics = env.task, env.physics
        self._objects = tuple(task.MANIPULATED)
        self._robot = task._geom_mask(physics, task.robot.robot_geom_ids(physics))
        model = physics.model.ptr
        moved = set()
        for name in self._objects:
            moved.update(int(g) for g in task.body_geoms(physics, task.scene.task_objects[name]))
        table = set(int(g) for g in task.table_geoms(physics))
        # Geom -> 0 ignored (the robot itself, the floor and walls), 1 an object to move, 2 the table top,
        # 3 anything else (collateral: other task objects, static ones, distractors).
        self._kind = np.full(model.ngeom, 3, np.int8)
        self._kind[model.geom_bodyid == 0] = 0
        self._kind[list(table)] = 2
        self._kind[list(moved)] = 1
        self._kind[self._robot] = 0
        self._ranges = task.robot.arm_joint_ranges(physics)
        self._positions: list[np.ndarray] = []
        self._last_grip = None
        self.counts = dict(gripper_switches=0, collateral_contact_steps=0, table_contact_steps=0,
                           joint_limit_steps=0)
        self.max_force = 0.0
        self.first_reach = self.first_grasp = None
        self.ever_near_goal = False
        self.held_now = False
        self._record_position()

    def _record_position(self) -> None:
        pos, _ = self.env.task.robot.tcp_pose(self.env.physics)
        self._positions.append(pos)

    def observe(self, action) -> None:
        import mujoco   # local: the runner's main process and the leaderboard import this module without MuJoCo
        task, physics = self.env.task, self.env.physics
        data, model = physics.data.ptr, physics.model.ptr
        step = task.steps
        self._record_position()
        grip = float(action[6]) > 0.0
        if self._last_grip is not None and grip != self._last_grip:
            self.counts["gripper_switches"] += 1
        self._last_grip = grip
        collateral = table = touched = False
        wrench = np.zeros(6)
        for i in range(data.ncon):
            g1, g2 = int(data.contact.geom1[i]), int(data.contact.geom2[i])
            if not (self._robot[g1] or self._robot[g2]):
                continue
            other = self._kind[g2] if self._robot[g1] else self._kind[g1]
            collateral |= other == 3
            table |= other == 2
            touched |= other == 1
            mujoco.mj_contactForce(model, data, i, wrench)
            self.max_force = max(self.max_force, float(wrench[0]))
        self.counts["collateral_contact_steps"] += int(collateral)
        self.counts["table_contact_steps"] += int(table)
        q = task.robot.proprio(physics)[8:14].astype(float)
        if np.any((q - self._ranges[:, 0] < JOINT_LIMIT_MARGIN) | (self._ranges[:, 1] - q < JOINT_LIMIT_MARGIN)):
            self.counts["joint_limit_steps"] += 1
        tcp = self._positions[-1]
        self.held_now = any(task.held_by_hand(physics, task.scene.task_objects[n]) for n in self._objects)
        if self.first_reach is None and (touched or self.held_now or any(
                norm(task.object_pose(physics, n)[0] - tcp) < REACH_DISTANCE for n in self._objects)):
            self.first_reach = step
        if self.held_now and self.first_grasp is None:
            self.first_grasp = step
        self.ever_near_goal |= bool(task.near_goal(physics))

    # Sums run left to right over Python floats (slim_envs.numerics): the same bits on every CPU.
    def _jerk(self) -> float:
        p = np.asarray(self._positions)
        if len(p) < 4:
            return 0.0
        jerk = np.diff(p, n=3, axis=0) / CONTROL_DT ** 3
        total = 0.0
        for x in row_norms(jerk).tolist():
            total += x * x
        return math.sqrt(total / len(jerk))

    def _path(self) -> float:
        p = np.asarray(self._positions)
        total = 0.0
        for x in (row_norms(np.diff(p, axis=0)).tolist() if len(p) > 1 else []):
            total += x
        return total

    def label(self, error) -> str:
        task, physics = self.env.task, self.env.physics
        final = task.INFO.milestones[-1]
        if error:
            return "policy_error"
        if final.name in task.reached:
            return "success"
        resting = [m for m in task.INFO.milestones[:-1] if m.hold_steps > 1]
        if any(m.name in task.reached and not task.last_flags.get(m.name) for m in resting):
            return "undid_milestone"
        near = bool(task.near_goal(physics))
        if self.held_now:
            return "timed_out_near_goal" if near else "timed_out_holding"
        if self.first_reach is None:
            return "never_reached"
        if self.first_grasp is None:
            return "reached_no_grasp"
        return "placed_short" if near else "grasped_then_dropped"

    def summary(self, error=None) -> dict:
        metrics = {"path_length_m": round(self._path(), 5), "rms_jerk": round(self._jerk(), 3),
                   **self.counts, "max_contact_force_n": round(self.max_force, 3),
                   "first_reach_step": self.first_reach, "first_grasp_step": self.first_grasp,
                   "ever_near_goal": self.ever_near_goal}
        return {"metrics": metrics, "failure": self.label(error)}


def funnel_stages(rec: dict) -> dict[str, bool]:
    """Which funnel stages an episode record reached (records without metrics: none known). Cumulative: a
    stage counts the episodes that got at least this far (a grasp is a reach; coming near the goal or
    finishing, even by pushing, passes the stages before)."""
    m = rec.get("metrics") or {}
    finished = rec.get("failure") == "success"
    near = bool(m.get("ever_near_goal")) or finished
    grasped = m.get("first_grasp_step") is not None or near
    return {"reached": m.get("first_reach_step") is not None or grasped, "grasped": grasped,
            "near_goal": near, "finished": finished}
