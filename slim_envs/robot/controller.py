"""Differential-IK end-effector controller: 7-D action -> joint velocity commands.

Each control step the action's deltas move a persistent target pose (so a zero action holds the pose
exactly instead of letting it drift). The target is kept within ``max_lead_*`` of the measured pose so a
blocked arm (pushing into the table) cannot wind up, and inside a workspace box. Every
``ik_every`` physics substeps the controller solves damped least squares on the tool-site Jacobian for the
joint velocities that close the pose error at ``gain`` 1/s, drops limited joints that would move
further into their limit, and scales all joint velocities uniformly to stay inside the actuators' limits
and slow enough that every joint can still brake to a stop within its share of the remaining error (the
joints' large armature and limited torque otherwise overshoot: 15% on a 0.5 rad turn, 6 mm on a 10 cm move).
"""
from __future__ import annotations

import dataclasses

import mujoco
import numpy as np


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    gain: float = 50.0                 # 1/s: fraction of the pose error closed per second
    damping: float = 0.05              # damped-least-squares lambda
    ik_every: int = 5                  # physics substeps between IK solves (4 solves per control step)
    max_lead_pos: float = 0.03         # m: how far the target may run ahead of the measured pose
    max_lead_rot: float = 0.3          # rad
    joint_limit_margin: float = 0.05   # rad: a limited joint this close to its limit may only move away
    # Workspace box for the tool centre (world frame, metres); the table top is z = 0.
    workspace_low: tuple[float, float, float] = (-0.45, 0.05, -0.01)
    workspace_high: tuple[float, float, float] = (0.45, 0.80, 0.60)
    finger_gain: float = 20.0          # 1/s: finger velocity command per rad of closure error
    # Fraction of each arm actuator's torque limit that braking may count on. The Jaco's joints carry
    # 2-4 kg m^2 of armature, so at full speed they need ~0.1 rad to stop; commanding more than they can
    # brake within the remaining error made the tool overshoot rotations by 15% and ring for 1.5 s.
    brake_fraction: float = 0.8


def quat_from_axis_angle(vec: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    angle = float(np.linalg.norm(vec))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    mujoco.mju_axisAngle2Quat(quat, vec / angle, angle)
    return quat


def rotation_error(target_quat: np.ndarray, current_quat: np.ndarray) -> np.ndarray:
    """World-frame axis-angle vector rotating ``current`` onto ``target``."""
    diff = np.empty(4)
    neg = np.empty(4)
    mujoco.mju_negQuat(neg, current_quat)
    mujoco.mju_mulQuat(diff, target_quat, neg)
    if diff[0] < 0:   # the short way round
        diff = -diff
    vel = np.empty(3)
    mujoco.mju_quat2Vel(vel, diff, 1.0)
    return vel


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
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        # Braking deceleration per joint; the inertia is mostly the joints' armature, so the home pose's
        # value serves everywhere.
        inertia = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, inertia)
        self._decel = self.config.brake_fraction * self._force / np.diag(inertia)[self._dofs]
        data.ctrl[self._act] = 0.0

    def set_delta(self, data, delta_pos: np.ndarray, delta_rot: np.ndarray) -> None:
        """Move the target by a world-frame delta, keeping it near the measured pose and in the box."""
        cfg = self.config
        pos, quat = self.site_pose(data)
        target = np.clip(self.target_pos + delta_pos, self._low, self._high)
        lead = target - pos
        dist = np.linalg.norm(lead)
        if dist > cfg.max_lead_pos:
            target = pos + lead * (cfg.max_lead_pos / dist)
        self.target_pos = target

        new_quat = np.empty(4)
        mujoco.mju_mulQuat(new_quat, quat_from_axis_angle(delta_rot), self.target_quat)
        mujoco.mju_normalize4(new_quat)
        lead_rot = rotation_error(new_quat, quat)
        angle = np.linalg.norm(lead_rot)
        if angle > cfg.max_lead_rot:
            mujoco.mju_mulQuat(new_quat, quat_from_axis_angle(lead_rot * (cfg.max_lead_rot / angle)), quat)
        self.target_quat = new_quat

    def update(self, model, data) -> None:
        """Solve for joint velocities and write them to the arm's velocity actuators."""
        cfg = self.config
        pos, quat = self.site_pose(data)
        twist = cfg.gain * np.concatenate([self.target_pos - pos, rotation_error(self.target_quat, quat)])
        mujoco.mj_jacSite(model, data, self._jacp, self._jacr, self._site)
        jac = np.vstack([self._jacp[:, self._dofs], self._jacr[:, self._dofs]])   # (6, n_arm)
        qvel = self._solve(jac, twist)
        q = data.qpos[self._qpos]
        blocked = self._limited & (((q < self._range[:, 0] + cfg.joint_limit_margin) & (qvel < 0))
                                   | ((q > self._range[:, 1] - cfg.joint_limit_margin) & (qvel > 0)))
        if blocked.any():
            jac[:, blocked] = 0.0
            qvel = self._solve(jac, twist)
            qvel[blocked] = 0.0
        # Each joint must be able to stop within its share of the remaining error (qvel / gain):
        # |qvel| <= sqrt(2 * decel * error). Scaling all joints by one factor keeps the tool's path straight.
        speed = np.abs(qvel)
        brake_speed = np.sqrt(2.0 * self._decel * speed / cfg.gain)
        scale = np.max(speed / np.minimum(self._vmax, brake_speed + 1e-12))
        if scale > 1.0:
            qvel = qvel / scale
        data.ctrl[self._act] = qvel

    def _solve(self, jac: np.ndarray, twist: np.ndarray) -> np.ndarray:
        lam2 = self.config.damping ** 2
        return jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), twist)
