"""The small robot interface the tasks talk to, so another arm can be added later.

A robot owns its MJCF entity, its cameras on the body, the mapping from the 7-D end-effector action to
actuator commands (once per control step), and its proprioception. Tasks never touch joints or actuators directly.
"""
from __future__ import annotations

import abc

import numpy as np


class Robot(abc.ABC):
    """An arm + hand driven by end-effector deltas (see ``slim_envs.spec`` for the action)."""

    #: name of the camera on the hand, as the compiled model knows it
    wrist_camera: str

    @property
    @abc.abstractmethod
    def entity(self):
        """The composer entity to attach to the arena."""

    @abc.abstractmethod
    def after_compile(self, physics) -> None:
        """Cache indices into the compiled model (called whenever the model is (re)compiled)."""

    @abc.abstractmethod
    def initialize_episode(self, physics, arm_qpos=None) -> None:
        """Put the robot in its home pose (or at ``arm_qpos``, which the ``robot_init`` condition draws
        near it), at rest, hand open. Deterministic: no randomness of its own."""

    @property
    @abc.abstractmethod
    def home_qpos(self) -> np.ndarray:
        """The arm's home joint angles."""

    @abc.abstractmethod
    def arm_joint_ranges(self, physics) -> np.ndarray:
        """(n, 2) joint limits of the arm (unlimited joints: +-inf)."""

    @abc.abstractmethod
    def set_action(self, physics, action: np.ndarray) -> None:
        """Take one validated, clipped action (7,) at the start of a control step and set the actuator
        commands for the whole step (MuJoCo's servos track them; nothing runs between substeps)."""

    @abc.abstractmethod
    def proprio(self, physics) -> np.ndarray:
        """float32 proprioception in the layout of ``slim_envs.spec.PROPRIO_LAYOUT``."""

    @abc.abstractmethod
    def tcp_pose(self, physics) -> tuple[np.ndarray, np.ndarray]:
        """Tool-centre position (3,) and orientation matrix (3, 3) in the world frame."""

    @abc.abstractmethod
    def hand_geom_ids(self, physics) -> np.ndarray:
        """Ids of every collision geom of the hand (for grasp and contact checks)."""

    @abc.abstractmethod
    def robot_geom_ids(self, physics) -> np.ndarray:
        """Ids of every collision geom of the robot, arm links and hand (an object any of them touches is
        not released)."""

    @abc.abstractmethod
    def finger_geom_groups(self, physics) -> list[np.ndarray]:
        """Collision geom ids per finger (for 'held between fingers' checks)."""
