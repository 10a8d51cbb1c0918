"""Carrying a MuJoCo state from one compiled model to another by element names.

Conditions edit the scene, and ``distractor`` adds free bodies, so the same task's state vector has a
different length and layout under another condition. The task's own elements (robot, task objects) keep
their names in every condition; a state is mapped by copying, name by name, joints' qpos and their
dofs' qvel / warm start / applied forces, actuators' ctrl and act, bodies' applied and mocap poses and
equality activations. Elements only the target has (the distractors) keep the values of a base state
(the target's seeded reset, which placed them). Plugin state is not mapped (no task uses plugins).
"""
from __future__ import annotations

import mujoco
import numpy as np

from slim_envs.demos import layout

_J = mujoco.mjtJoint
_QPOS_SIZE = {int(_J.mjJNT_FREE): 7, int(_J.mjJNT_BALL): 4, int(_J.mjJNT_SLIDE): 1, int(_J.mjJNT_HINGE): 1}
_DOF_SIZE = {int(_J.mjJNT_FREE): 6, int(_J.mjJNT_BALL): 3, int(_J.mjJNT_SLIDE): 1, int(_J.mjJNT_HINGE): 1}


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> dict[str, int]:
    out: dict[str, int] = {}
    for i in range(count):
        name = mujoco.mj_id2name(model, obj, i)
        if not name:
            continue
        if name in out:
            raise ValueError(f"two {str(obj).split('_')[-1].lower()}s are named {name!r}; states cannot be mapped by name")
        out[name] = i
    return out


def _pairs(src: mujoco.MjModel, dst: mujoco.MjModel, obj, count_attr: str):
    a, b = _names(src, obj, getattr(src, count_attr)), _names(dst, obj, getattr(dst, count_attr))
    return [(a[n], b[n]) for n in sorted(a.keys() & b.keys(), key=lambda n: b[n])]


def _spans(pairs, src_adr, dst_adr, sizes) -> tuple[np.ndarray, np.ndarray]:
    s = [np.arange(src_adr[i], src_adr[i] + sizes[k]) for k, (i, _) in enumerate(pairs)]
    d = [np.arange(dst_adr[j], dst_adr[j] + sizes[k]) for k, (_, j) in enumerate(pairs)]
    return (np.concatenate(s).astype(int), np.concatenate(d).astype(int)) if s else (np.zeros(0, int),) * 2


class StateMap:
    """Maps states (``layout.STATE_SPEC_NAME``) of ``src`` onto ``dst``; ``missing`` names the task joints
    ``dst`` lacks (a mapping that loses them would not show the same episode)."""

    def __init__(self, src: mujoco.MjModel, dst: mujoco.MjModel):
        self.src, self.dst = src, dst
        self._src_data, self._dst_data = mujoco.MjData(src), mujoco.MjData(dst)
        self.spec = layout.state_spec()
        joints = _pairs(src, dst, mujoco.mjtObj.mjOBJ_JOINT, "njnt")
        src_joints = set(_names(src, mujoco.mjtObj.mjOBJ_JOINT, src.njnt))
        self.missing = sorted(src_joints - set(_names(dst, mujoco.mjtObj.mjOBJ_JOINT, dst.njnt)))
        for i, j in joints:
            if src.jnt_type[i] != dst.jnt_type[j]:
                raise ValueError(f"joint {mujoco.mj_id2name(dst, mujoco.mjtObj.mjOBJ_JOINT, j)!r} has another type "
                                 "in the target model")
        qsize = [_QPOS_SIZE[int(src.jnt_type[i])] for i, _ in joints]
        dsize = [_DOF_SIZE[int(src.jnt_type[i])] for i, _ in joints]
        self._qpos = _spans(joints, src.jnt_qposadr, dst.jnt_qposadr, qsize)
        self._dof = _spans(joints, src.jnt_dofadr, dst.jnt_dofadr, dsize)
        actuators = _pairs(src, dst, mujoco.mjtObj.mjOBJ_ACTUATOR, "nu")
        self._ctrl = (np.array([i for i, _ in actuators], int), np.array([j for _, j in actuators], int))
        with_act = [(i, j) for i, j in actuators if src.actuator_actnum[i] > 0]
        self._act = _spans(with_act, src.actuator_actadr, dst.actuator_actadr,
                           [int(src.actuator_actnum[i]) for i, _ in with_act])
        bodies = _pairs(src, dst, mujoco.mjtObj.mjOBJ_BODY, "nbody")
        self._body = (np.array([i for i, _ in bodies], int), np.array([j for _, j in bodies], int))
        mocap = [(src.body_mocapid[i], dst.body_mocapid[j]) for i, j in bodies
                 if src.body_mocapid[i] >= 0 and dst.body_mocapid[j] >= 0]
        self._mocap = (np.array([i for i, _ in mocap], int), np.array([j for _, j in mocap], int))
        eqs = _pairs(src, dst, mujoco.mjtObj.mjOBJ_EQUALITY, "neq")
        self._eq = (np.array([i for i, _ in eqs], int), np.array([j for _, j in eqs], int))

    def __call__(self, state: np.ndarray, base: np.ndarray) -> np.ndarray:
        """``state`` (of src) carried onto ``base`` (a state of dst); returns a new dst state."""
        s, d = self._src_data, self._dst_data
        mujoco.mj_setState(self.src, s, np.asarray(state, np.float64), self.spec)
        mujoco.mj_setState(self.dst, d, np.asarray(base, np.float64), self.spec)
        d.time = s.time
        d.qpos[self._qpos[1]] = s.qpos[self._qpos[0]]
        for field in ("qvel", "qacc_warmstart", "qfrc_applied"):
            getattr(d, field)[self._dof[1]] = getattr(s, field)[self._dof[0]]
        d.ctrl[self._ctrl[1]] = s.ctrl[self._ctrl[0]]
        d.act[self._act[1]] = s.act[self._act[0]]
        d.xfrc_applied[self._body[1]] = s.xfrc_applied[self._body[0]]
        d.mocap_pos[self._mocap[1]] = s.mocap_pos[self._mocap[0]]
        d.mocap_quat[self._mocap[1]] = s.mocap_quat[self._mocap[0]]
        d.eq_active[self._eq[1]] = s.eq_active[self._eq[0]]
        if self.src.nuserdata == self.dst.nuserdata:
            d.userdata[:] = s.userdata
        out = np.empty(mujoco.mj_stateSize(self.dst, self.spec), np.float64)
        mujoco.mj_getState(self.dst, d, out, self.spec)
        return out
