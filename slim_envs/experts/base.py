"""The scripted experts' interpreter: one loop that plays a plan table over the 7-D action interface.

An expert is a policy: it reads only the observation's documented ``privileged`` dict (the true
``proprio`` among it) and returns chunks of actions. Its plan is data: tables of phases
(``slim_envs.experts.phases``: each row a target pose, a gripper command, an exit test, a step budget and
a speed), bound at the first observation of an episode to that episode's seeded draws. ``act`` steps the
commanded pose toward the present phase's target until its exit test holds, then moves to the next row.
Seeded noise perturbs the waypoints (the draws) and the actions so demonstrations differ.
"""
from __future__ import annotations

import math
from typing import Callable

import mujoco
import numpy as np

from slim_envs.experts.phases import Now, Phase, Pose, Round
from slim_envs.numerics import norm, quat_axis  # noqa: F401 - re-exported
from slim_envs.policies.base import Policy
from slim_envs.robot.controller import ControllerConfig, quat_from_axis_angle, rotation_error
from slim_envs.spec import MAX_DELTA_POS, MAX_DELTA_ROT

OPEN, CLOSE = -1.0, 1.0
DOWN_QUAT = np.array([0.0, 1.0, 0.0, 0.0])   # tool +z pointing down, closing axis along world +x


def down_quat_with_yaw(yaw: float) -> np.ndarray:
    """Tool pointing straight down with its closing axis at angle ``yaw`` from world +x."""
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]), DOWN_QUAT)
    return out


def wrap_half_turn(angle: float) -> float:
    """The equivalent of ``angle`` in (-pi/2, pi/2]: a two-sided pinch is symmetric under a half turn."""
    return (angle + np.pi / 2) % np.pi - np.pi / 2


def _clip_max(vec: np.ndarray, limit: float) -> np.ndarray:
    """Scale ``vec`` so its largest component is at most ``limit`` (direction kept)."""
    peak = float(np.max(np.abs(vec)))
    return vec * (limit / peak) if peak > limit else vec


def _clip_norm(vec: np.ndarray, limit: float) -> np.ndarray:
    length = norm(vec)
    return vec * (limit / length) if length > limit else vec


def _rotate(rotvec: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """World-frame rotation ``rotvec`` (axis-angle) applied to ``quat``, as the controller applies deltas."""
    out = np.empty(4)
    mujoco.mju_mulQuat(out, quat_from_axis_angle(rotvec), quat)
    mujoco.mju_normalize4(out)
    return out


class ScriptedExpert(Policy):
    """Plays the rounds ``plan`` returns at the first observation of an episode, phase after phase."""

    uses_privileged = True
    pos_tolerance = 0.006
    rot_tolerance = 0.08
    action_noise = 0.05
    # The controller keeps a target pose that each action's deltas move, clipped to within its max lead of
    # the measured pose. The expert keeps its own copy of that target and stays inside the lead (with a
    # margin for the action noise), so the copy is exact and a lagging arm never winds the target up.
    max_lead_pos = 0.8 * ControllerConfig.max_lead_pos
    max_lead_rot = 0.8 * ControllerConfig.max_lead_rot

    def __init__(self, seed: int = 0):
        self._base_seed = int(seed)
        self.rng = np.random.default_rng(self._base_seed)
        self.phases: list[Phase] = []
        self.phase_index = 0
        self.phase_steps = 0
        self.memory: dict = {}
        self._command: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self, instruction: str, seed: int | None = None) -> None:
        """Start an episode; ``seed`` (the runner passes the episode's policy seed) fixes the noise."""
        if seed is not None:
            self._base_seed = int(seed)
        self.rng = np.random.default_rng(self._base_seed)
        self.phases = []
        self.phase_index = 0
        self.phase_steps = 0
        self.memory = {}
        self._command = None

    def plan(self, obs: dict) -> list[Round]:
        """The episode's plan tables bound to its values; every seeded draw is made here (or by a target
        the first time it is asked for), in a fixed order, so an episode's actions follow from its seed."""
        raise NotImplementedError

    def bind(self, obs: dict) -> list[Phase]:
        return [phase for rnd in self.plan(obs) for phase in rnd.phases()]

    # ------------------------------------------------------------------ what targets and exit tests read
    def hold(self, obs: dict, key: str, fn: Callable):
        """Freeze a target the first time it is asked for (so a moving object cannot drag it)."""
        if key not in self.memory:
            self.memory[key] = fn(obs)
        return self.memory[key]

    # The true proprio (privileged): sensor noise (the ``noise`` condition) is for learned policies.
    @staticmethod
    def tcp(obs: dict) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(obs["privileged"]["proprio"], float)
        return p[0:3], p[3:7]

    @staticmethod
    def gripper_closure(obs: dict) -> float:
        return float(obs["privileged"]["proprio"][7])

    def near(self, obs: dict, pose: Pose, pos_tol: float | None = None) -> bool:
        """The tool is at ``pose``: within ``pos_tol`` (default ``pos_tolerance``) and ``rot_tolerance``."""
        pos, quat = self.tcp(obs)
        tpos, tquat = pose
        return (norm(tpos - pos) < (pos_tol or self.pos_tolerance)
                and norm(rotation_error(tquat, quat)) < self.rot_tolerance)

    def closure_settled(self, obs: dict, min_steps: int, tol: float = 0.004) -> bool:
        """Closing has stopped: the closure changed less than ``tol`` over the last 3 steps."""
        history = self.memory.setdefault("closure_history", [])
        history.append(self.gripper_closure(obs))
        return self.phase_steps >= min_steps and abs(history[-1] - history[-4]) < tol if len(history) >= 4 else False

    def jitter(self, scale: float, size: int = 3) -> np.ndarray:
        return self.rng.uniform(-scale, scale, size)

    # ------------------------------------------------------------------ the policy
    def act(self, observation: dict) -> np.ndarray:
        if not self.phases:
            self.phases = self.bind(observation)
        while self.phase_index < len(self.phases):
            phase = self.phases[self.phase_index]
            now = Now(self, observation, phase)
            if self.phase_steps >= phase.max_steps or phase.until(now):
                self.phase_index += 1
                self.phase_steps = 0
                self.memory.pop("closure_history", None)
                continue
            break
        else:
            return np.array([[0, 0, 0, 0, 0, 0, self.phases[-1].gripper]], np.float32)
        self.phase_steps += 1
        pos, quat = self.tcp(observation)
        if self._command is None:
            self._command = (pos.copy(), quat.copy())
        cmd_pos, cmd_quat = self._command
        tpos, tquat = now.target()
        # Step the commanded pose toward the phase target at the phase's speed, never leading the measured
        # pose by more than the controller allows (so the controller never clips it and our copy of its
        # target stays exact).
        step = _clip_max(tpos - cmd_pos, phase.speed * MAX_DELTA_POS)
        next_pos = pos + _clip_norm(cmd_pos + step - pos, self.max_lead_pos)
        step_rot = _clip_max(rotation_error(tquat, cmd_quat), phase.speed * MAX_DELTA_ROT)
        next_quat = _rotate(step_rot, cmd_quat)
        lead_rot = rotation_error(next_quat, quat)
        if norm(lead_rot) > self.max_lead_rot:
            next_quat = _rotate(_clip_norm(lead_rot, self.max_lead_rot), quat)
        dpos = (next_pos - cmd_pos) / MAX_DELTA_POS
        drot = rotation_error(next_quat, cmd_quat) / MAX_DELTA_ROT
        action = np.concatenate([dpos, drot, [phase.gripper]])
        action[:6] += self.rng.normal(0.0, self.action_noise, 6) * (np.abs(action[:6]) > 0.2)
        action = np.clip(action, -1.0, 1.0).astype(np.float32)
        # The controller moves its target by exactly the (clipped, noisy) action: track that, not the plan.
        self._command = (cmd_pos + action[:3].astype(float) * MAX_DELTA_POS,
                         _rotate(action[3:6].astype(float) * MAX_DELTA_ROT, cmd_quat))
        return action[None]

    @property
    def phase_name(self) -> str:
        return self.phases[self.phase_index].name if self.phase_index < len(self.phases) else "done"
