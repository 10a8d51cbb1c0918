"""dm_control's bundled Kinova Jaco arm + three-finger hand as the benchmark robot.

Model changes we make (documented because they change behaviour from dm_control's defaults):
- ``gravcomp="1"`` on every arm and hand body: velocity servos alone let the arm sag ~1 cm in 2 s.
- The tool centre is the hand's ``pinchsite`` (+z along the fingers, x the closing axis).
- Finger actuators: dm_control's velocity servos are replaced by position servos on the finger angle
  (kp = FINGER_KP, kv = FINGER_KV: the velocity servo's gain 10 times the former 20/s closure gain), so
  MuJoCo tracks the gripper command between control steps with no Python per substep; ``forcerange``
  raised from 1 to FINGER_FORCE N m (the thumb, which opposes two fingers, twice that) so light dishes
  and blocks can be held 10 cm out from the palm (1 N m, dm_control's value, drops them) and the pinch
  is balanced.
- A wrist camera on the hand, mounted beside the palm (perpendicular to the closing axis, so the
  fingers do not block it), looking along the fingers.
"""
from __future__ import annotations

import numpy as np
import mujoco
from dm_control.entities.manipulators import kinova

from slim_envs.arena import lookat_xyaxes
from slim_envs.numerics import transform_points
from slim_envs.robot.base import Robot
from slim_envs.robot.controller import ControllerConfig, EndEffectorController
from slim_envs.spec import MAX_DELTA_POS, MAX_DELTA_ROT, PROPRIO_DIM

FINGER_OPEN, FINGER_CLOSED = 0.15, 1.35      # finger joint angle (rad) at -1 / +1 gripper action
FINGER_FORCE = 2.0                            # N m per finger actuator
FINGER_KP = 200.0                             # N m / rad: the grip force saturates at FINGER_FORCE
FINGER_KV = 10.0                              # N m s / rad: with the joints' 0.1 armature, about critically damped
WRIST_CAMERA_FOVY = 75.0
# Elbow-up home pose (arm joints 1-6, rad): tool centre ~(0, 0.40, 0.30) m, pointing straight down,
# closing axis along world x. Found once with IK (see tests/test_robot.py, which re-derives the pose).
HOME_QPOS = np.array([-1.4372, 2.7832, 4.6836, 0.4254, -1.4724, 0.5590])


class _ServoHand(kinova.JacoHand):
    """dm_control's Jaco hand with position servos on the fingers (see the module docstring)."""

    def _build(self, *args, **kwargs):
        super()._build(*args, **kwargs)
        for act in self._finger_actuators:
            act.remove()
        self._finger_actuators = [
            joint.root.actuator.add("position", joint=joint, name=joint.name, kp=FINGER_KP, kv=FINGER_KV,
                                    ctrllimited=True, ctrlrange=(FINGER_OPEN, FINGER_CLOSED),
                                    forcelimited=True, forcerange=(-FINGER_FORCE, FINGER_FORCE))
            for joint in self._joints]


class JacoRobot(Robot):
    """Jaco arm + hand behind the :class:`Robot` interface."""

    wrist_camera = "jaco_arm/jaco_hand/wrist"

    def __init__(self, controller: ControllerConfig = ControllerConfig()):
        self._arm = kinova.JacoArm()
        self._hand = _ServoHand(use_pinch_site_as_tcp=True)
        self._arm.attach(self._hand)
        # The thumb (finger_1) opposes two fingers: twice their torque balances the pinch, so it does not
        # push the object sideways out of the grasp.
        for i, act in enumerate(self._hand.actuators):
            force = FINGER_FORCE * (2.0 if i == 0 else 1.0)
            act.forcerange = (-force, force)
        # Gravity compensation must be in the MJCF: MuJoCo sizes it at compile time (model.ngravcomp), so
        # setting body_gravcomp afterwards does nothing. (Attachment frames carry no attribute of their own.)
        for part in (self._arm, self._hand):
            for body in part.mjcf_model.find_all("body"):
                if body.tag == "body" and "gravcomp" in body.spec.attributes:
                    body.gravcomp = 1.0
        self._add_wrist_camera()
        self._controller_config = controller
        self._controller: EndEffectorController | None = None
        self._home_quat = np.array([1.0, 0.0, 0.0, 0.0])

    def _add_wrist_camera(self) -> None:
        # In the pinch-site frame: approach +z, closing axis x. Sit 7 cm to the side (-y, where no finger
        # sweeps) and 9 cm back, looking at a point 6 cm beyond the fingertips' pinch point.
        site = self._hand.tool_center_point
        site_quat = np.asarray(site.quat, float)
        site_pos = np.asarray(site.pos, float)
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, site_quat)
        rot = rot.reshape(3, 3)
        cam_local, look_local = np.array([0.0, -0.075, -0.09]), np.array([0.0, 0.0, 0.06])
        up_local = np.array([0.0, -1.0, 0.0])
        pos = site_pos + transform_points(cam_local, rot)
        xyaxes = lookat_xyaxes(pos, site_pos + transform_points(look_local, rot), up=transform_points(up_local, rot))
        site.parent.add("camera", name="wrist", pos=pos, xyaxes=xyaxes, fovy=WRIST_CAMERA_FOVY)

    @property
    def entity(self):
        return self._arm

    @property
    def home_qpos(self) -> np.ndarray:
        return HOME_QPOS.copy()

    def arm_joint_ranges(self, physics) -> np.ndarray:
        """(6, 2) joint limits of the arm (unlimited joints: +-inf)."""
        joints = physics.bind(self._arm.joints)
        limited = np.asarray(joints.limited, bool) if joints.limited is not None else np.zeros(6, bool)
        return np.where(limited[:, None], np.asarray(joints.range, float), [-np.inf, np.inf])

    @property
    def arm(self):
        return self._arm

    @property
    def hand(self):
        return self._hand

    def after_compile(self, physics) -> None:
        model = physics.model.ptr
        joints = physics.bind(self._arm.joints)
        actuators = physics.bind(self._arm.actuators)
        limited = np.asarray(joints.limited, bool) if joints.limited is not None else np.zeros(6, bool)
        self._arm_qpos = np.asarray(joints.qposadr, int)
        self._arm_dofs = np.asarray(joints.dofadr, int)
        self._arm_act = np.asarray(actuators.element_id, int)
        fingers = physics.bind(self._hand.joints)
        self._finger_qpos = np.asarray(fingers.qposadr, int)
        self._finger_dofs = np.asarray(fingers.dofadr, int)
        self._finger_act = np.asarray(physics.bind(self._hand.actuators).element_id, int)
        self._site = int(physics.bind(self._hand.tool_center_point).element_id)
        self._controller = EndEffectorController(
            self._controller_config, site_id=self._site, dof_ids=self._arm_dofs, qpos_ids=self._arm_qpos,
            actuator_ids=self._arm_act, velocity_limits=np.asarray(actuators.ctrlrange)[:, 1].copy(),
            joint_ranges=np.asarray(joints.range).copy(), joint_limited=limited,
            torque_limits=np.asarray(actuators.forcerange)[:, 1].copy())
        hand_bodies = {int(physics.bind(b).element_id) for b in self._hand.mjcf_model.find_all("body")}
        geom_body = model.geom_bodyid
        collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        self._hand_geoms = np.array([g for g in range(model.ngeom) if geom_body[g] in hand_bodies and collides[g]])
        robot_bodies = hand_bodies | {int(physics.bind(b).element_id) for b in self._arm.mjcf_model.find_all("body")}
        self._robot_geoms = np.array([g for g in range(model.ngeom) if geom_body[g] in robot_bodies and collides[g]])
        self._fingers = []
        for i in (1, 2, 3):
            bodies = {int(physics.bind(b).element_id) for b in self._hand.mjcf_model.find_all("body")
                      if b.name in (f"b_finger_{i}", f"b_finger_tip_{i}")}
            self._fingers.append(np.array([g for g in range(model.ngeom) if geom_body[g] in bodies and collides[g]]))

    def initialize_episode(self, physics, arm_qpos: np.ndarray = HOME_QPOS) -> None:
        """Arm at ``arm_qpos`` (the home pose unless a condition moves it), hand open, at rest; the
        controller holds that pose."""
        data = physics.data.ptr
        data.qpos[self._arm_qpos] = arm_qpos
        data.qpos[self._finger_qpos] = FINGER_OPEN
        data.qvel[self._arm_dofs] = 0.0
        data.qvel[self._finger_dofs] = 0.0
        mujoco.mj_forward(physics.model.ptr, data)
        self._controller.reset(physics.model.ptr, data)
        # The proprio quaternion's sign is fixed to the home orientation's hemisphere (see proprio()).
        mujoco.mju_mat2Quat(self._home_quat, data.site_xmat[self._site])
        data.ctrl[self._finger_act] = FINGER_OPEN

    def set_action(self, physics, action: np.ndarray) -> None:
        data = physics.data.ptr
        self._controller.set_delta(data, action[0:3] * MAX_DELTA_POS, action[3:6] * MAX_DELTA_ROT)
        self._controller.update(physics.model.ptr, data)
        # The finger servos track the target angle inside MuJoCo for the whole control step.
        data.ctrl[self._finger_act] = FINGER_OPEN + (float(action[6]) + 1.0) * 0.5 * (FINGER_CLOSED - FINGER_OPEN)

    def tcp_pose(self, physics) -> tuple[np.ndarray, np.ndarray]:
        data = physics.data.ptr
        return data.site_xpos[self._site].copy(), data.site_xmat[self._site].reshape(3, 3).copy()

    @property
    def controller(self) -> EndEffectorController:
        return self._controller

    def gripper_closure(self, physics) -> float:
        q0, q1, q2 = physics.data.ptr.qpos[self._finger_qpos].tolist()
        closure = ((q0 + q1 + q2) / 3.0 - FINGER_OPEN) / (FINGER_CLOSED - FINGER_OPEN)
        return min(1.0, max(0.0, closure))

    def proprio(self, physics) -> np.ndarray:
        data = physics.data.ptr
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.site_xmat[self._site])
        # q and -q are one rotation. "w >= 0" flips the sign whenever w crosses 0, which it does all the
        # time with the tool pointing down (w ~ 0 there). The hemisphere of the home orientation flips
        # only 180 degrees away from home, which no task reaches: the proprio stays continuous.
        h = self._home_quat
        if quat[0] * h[0] + quat[1] * h[1] + quat[2] * h[2] + quat[3] * h[3] < 0:
            quat = -quat
        out = np.empty(PROPRIO_DIM, np.float32)
        out[0:3] = data.site_xpos[self._site]
        out[3:7] = quat
        out[7] = self.gripper_closure(physics)
        out[8:14] = data.qpos[self._arm_qpos]
        out[14:17] = data.qpos[self._finger_qpos]
        return out

    def hand_geom_ids(self, physics) -> np.ndarray:
        return self._hand_geoms

    def robot_geom_ids(self, physics) -> np.ndarray:
        return self._robot_geoms

    def finger_geom_groups(self, physics) -> list[np.ndarray]:
        return self._fingers
