"""Differential-IK end-effector controller: 7-D action -> arm joint velocity commands, once per control step.

Each control step the action's deltas move a persistent target pose (so a zero action holds the pose
exactly instead of letting it drift). The target is kept within ``max_lead_*`` of the measured pose so a
blocked arm (pushing into the table) cannot wind up, and inside a workspace box. Then, once per control
step, the controller solves damped least squares on the tool-site Jacobian for the joint displacement
that closes the pose error, turns it into the joint velocities that would close it within
``1 / gain`` seconds, drops limited joints that would move further into their limit, and scales all joint
velocities uniformly to stay inside the actuators' limits and slow enough that every joint can still
brake to a stop within its remaining error (the joints' large armature and limited torque otherwise
overshoot). The arm's velocity servos and the fingers' position servos then track those commands inside
MuJoCo for all the control step's substeps: no Python runs between substeps.

Numerics: MuJoCo's own matrix functions and fixed-order arithmetic only (see ``slim_envs.numerics``), so
the commands have the same bits on every CPU.
"""
from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from slim_envs.numerics import norm, quat_from_axis_angle, rotation_error  # noqa: F401 - re-exported


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    # 1/s: the joint velocities close the pose error within 1 / gain seconds. 20/s = one control step: the
    # velocity servos (time constant armature / kv = 8 ms) reach the command well inside the step, so the
    # arm lags a moving target by about one step and never overshoots a still one.
    gain: float = 20.0
    damping: float = 0.05              # damped-least-squares lambda
    max_lead_pos: float = 0.03         # m: how far the target may run ahead of the measured pose
    max_lead_rot: float = 0.3          # rad
    joint_limit_margin: float = 0.05   # rad: a limited joint this close to its limit may only move away
    # Workspace box for the tool centre (world frame, metres); the table top is z = 0.
    workspace_low: tuple[float, float, float] = (-0.45, 0.05, -0.01)
    workspace_high: tuple[float, float, float] = (0.45, 0.80, 0.60)
    # Fraction of each arm actuator's torque limit that braking may count on. The Jaco's joints carry
    # 2-4 kg m^2 of armature, so at full speed they need ~0.1 rad to stop; commanding more than they can
    # brake within the remaining error made the tool overshoot rotations by 15% and ring for 1.5 s.
    brake_fraction: float = 0.8


class EndEffectorController:
    """Holds the target pose and turns it into arm joint velocity commands."""

    def __init__(self, config: ControllerConfig, *, site_id: int, dof_ids: np.ndarray, qpos_ids: np.ndarray,
                 actuator_ids: np.ndarray, velocity_limits: np.ndarray, joint_ranges: np.ndarray,
                 joint_limited: np.ndarray, torque_limits: np.ndarray):
        self.config = config
        self._site = site_id
        self._dofs = dof_ids
        self._qpos = qpos_ids
        self._act = actuator_ids
        self._vmax = velocity_limits
        self._range = joint_ranges
        self._limited = joint_limited
        self._force = torque_limits
        self._low = np.asarray(config.workspace_low)
        self._high = np.asarray(config.workspace_high)
        self.target_pos = np.zeros(3)
        self.target_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self._jacp = None
        self._jacr = None
        self._decel = None

    def site_pose(self, data) -> tuple[np.ndarray, np.ndarray]:
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.site_xmat[self._site])
        return data.site_xpos[self._site].copy(), quat

    def reset(self, model, data) -> None:
        """Target = the current pose (call after the arm is placed and mj_forward has run)."""
        self.target_pos, self.target_quat = self.site_pose(data)
        self._jac = np.zeros((6, model.nv))    # rows 0-2 translation, 3-5 rotation (both C-contiguous)
        self._jacp, self._jacr = self._jac[:3], self._jac[3:]
        # Braking deceleration per joint; the inertia is mostly the joints' armature, so the home pose's
        # value serves everywhere. (mj_fullM is MuJoCo's own code: no BLAS.)
        inertia = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, inertia)
        diag = np.array([inertia[d, d] for d in self._dofs])
        self._decel = self.config.brake_fraction * self._force / diag
        data.ctrl[self._act] = 0.0

    def set_delta(self, data, delta_pos: np.ndarray, delta_rot: np.ndarray) -> None:
        """Move the target by a world-frame delta, keeping it near the measured pose and in the box."""
        cfg = self.config
        pos, quat = self.site_pose(data)
        target = np.clip(self.target_pos + delta_pos, self._low, self._high)
        lead = target - pos
        dist = norm(lead)
        if dist > cfg.max_lead_pos:
            target = pos + lead * (cfg.max_lead_pos / dist)
        self.target_pos = target

        new_quat = np.empty(4)
        mujoco.mju_mulQuat(new_quat, quat_from_axis_angle(delta_rot), self.target_quat)
        mujoco.mju_normalize4(new_quat)
        lead_rot = rotation_error(new_quat, quat)
        angle = norm(lead_rot)
        if angle > cfg.max_lead_rot:
            mujoco.mju_mulQuat(new_quat, quat_from_axis_angle(lead_rot * (cfg.max_lead_rot / angle)), quat)
        self.target_quat = new_quat

    def update(self, model, data) -> None:
        """Solve for joint velocities and write them to the arm's velocity actuators (once per control step)."""
        cfg = self.config
        pos, quat = self.site_pose(data)
        error = np.empty(6)
        error[:3] = self.target_pos - pos
        error[3:] = rotation_error(self.target_quat, quat)
        mujoco.mj_jacSite(model, data, self._jacp, self._jacr, self._site)
        jac = self._jac[:, self._dofs]                                            # (6, n_arm), a copy
        step = self._solve(jac, error)                                            # (n_arm,) rad
        q = data.qpos[self._qpos]
        blocked = self._limited & (((q < self._range[:, 0] + cfg.joint_limit_margin) & (step < 0))
                                   | ((q > self._range[:, 1] - cfg.joint_limit_margin) & (step > 0)))
        if blocked.any():
            jac[:, blocked] = 0.0
            step = self._solve(jac, error)
            step[blocked] = 0.0
        qvel = cfg.gain * step
        # Each joint must be able to stop within its remaining error |step|: |qvel| <= sqrt(2 decel |step|).
        # Scaling all joints by one factor keeps the tool's path straight.
        speed = np.abs(qvel)
        brake_speed = np.sqrt(2.0 * self._decel * np.abs(step))
        scale = float(np.max(speed / np.minimum(self._vmax, brake_speed + 1e-12)))
        if scale > 1.0:
            qvel = qvel / scale
        data.ctrl[self._act] = qvel

    def _solve(self, jac: np.ndarray, error: np.ndarray) -> np.ndarray:
        """Damped least squares ``jac.T (jac jac.T + lambda^2 I)^-1 error`` with MuJoCo's matrix code."""
        n = jac.shape[0]
        system = np.empty((n, n))
        mujoco.mju_mulMatMatT(system, jac, jac)
        system.flat[::n + 1] += self.config.damping ** 2
        mujoco.mju_cholFactor(system, 0.0)
        rhs = np.empty(n)
        mujoco.mju_cholSolve(rhs, system, error)
        out = np.empty(jac.shape[1])
        mujoco.mju_mulMatTVec(out, jac, rhs)
        return out


__all__ = ["ControllerConfig", "EndEffectorController", "quat_from_axis_angle", "rotation_error"]
