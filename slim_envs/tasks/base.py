"""Shared machinery of the tabletop tasks; a concrete task is one file implementing a few hooks.

The task does not build the world: ``slim_envs.env.make`` builds the Scene (``slim_envs.scene``: arena,
robot, physics options), the task adds its objects to it, and the condition edits it afterwards. The task
knows nothing of conditions, seeds or trials: the episode (``slim_envs.episode_state.Episode``) owns those,
calls ``initialize_layout`` with the trial's layout generator and applies the condition.

Hooks a task implements (see ``carrot_in_bowl.py`` for the pattern):
- ``build_scene(self)``: create props and add them with ``self.scene.add_object`` (before compile).
- ``initialize_layout(self, physics, rng)``: place the task objects for this trial (after compile).
- ``evaluate(self, physics) -> dict[str, bool]``: the task's named flags at this instant.
- ``task_privileged(self, physics) -> dict``: extra privileged facts for experts (optional).
- ``check_substeps(self, physics)``: a check that must run inside the control step (optional; wipe_board
  erases marks every ``SUBSTEP_CHECK_EVERY`` physics substeps).
- ``MANIPULATED`` and ``near_goal(self, physics)``: the objects to move and "close to done", the facts of
  the episode trace's failure label (``slim_envs.evaluation.trace``; never scored).

The base class latches milestones (a milestone counts once it was verified at any step), derives the
score (furthest milestone), terminates on full completion, and provides the privileged observation
(task object poses), the layout digest and the final-state digest. The task objects and their geometry
are the Scene's (``self.scene.add_object``, ``self.scene.collision_points``, ...).
"""
from __future__ import annotations

import dataclasses
import hashlib

import mujoco
import numpy as np
from dm_control import composer
from dm_control.rl import control
from dm_env import specs

from slim_envs.scene import PHYSICS_TIMESTEP, Scene
from slim_envs.spec import ACTION_DIM, CONTROL_DT

N_SUBSTEPS = int(round(CONTROL_DT / PHYSICS_TIMESTEP))
# MuJoCo's warnings that mean the state is no longer physical (dm_control's PhysicsError conditions).
_DIVERGENCE_WARNINGS = np.array([int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQVEL),
                                 int(mujoco.mjtWarning.mjWARN_BADQPOS)])


@dataclasses.dataclass(frozen=True)
class Milestone:
    name: str          # the flag of ``evaluate`` that verifies it
    score: float       # 0.5 or 1.0
    hold_steps: int = 1   # consecutive control steps the flag must hold (e.g. "at rest", not a bounce)


@dataclasses.dataclass(frozen=True)
class TaskInfo:
    id: str
    instruction: str
    horizon: int                         # control steps; well above the expert's median episode length
    milestones: tuple[Milestone, ...]    # in increasing score; the last one is full completion


class TableTask(composer.Task):
    """A tabletop task with the Jaco robot and latched milestones."""

    INFO: TaskInfo
    #: physics substeps between calls of ``check_substeps`` (None: the task has no in-step check)
    SUBSTEP_CHECK_EVERY: int | None = None
    #: task objects whose colour the instruction names (an appearance change keeps their hue)
    COLOUR_NAMED: tuple[str, ...] = ()
    #: the free task objects the robot is there to move (the episode trace's reach and grasp facts)
    MANIPULATED: tuple[str, ...] = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        every = cls.SUBSTEP_CHECK_EVERY
        # advance() runs N_SUBSTEPS // every blocks: a remainder would silently shorten every control step.
        if every is not None and (every < 1 or N_SUBSTEPS % every):
            raise TypeError(f"{cls.__name__}.SUBSTEP_CHECK_EVERY = {every} must be a positive divisor of the "
                            f"{N_SUBSTEPS} physics substeps per control step")

    def __init__(self, scene: Scene):
        """The task's objects join ``scene`` (``build_scene``); ``slim_envs.env.make`` built the scene and
        its episode applies the condition to it afterwards."""
        self.scene = scene
        self.build_scene()
        self.set_timesteps(control_timestep=CONTROL_DT, physics_timestep=PHYSICS_TIMESTEP)
        self._reset_episode_state()

    @classmethod
    def new_scene(cls) -> Scene:
        """A fresh Scene for this task (arena, robot, physics options; no task objects yet)."""
        return Scene(cls.INFO.id, cls.INFO.instruction, cls.COLOUR_NAMED)

    @property
    def robot(self):
        """The Scene's robot (the task files' and experts' tests' name for it)."""
        return self.scene.robot

    # ----------------------------------------------------------------- hooks for concrete tasks
    def build_scene(self) -> None:
        raise NotImplementedError

    def initialize_layout(self, physics, rng: np.random.Generator) -> None:
        raise NotImplementedError

    def evaluate(self, physics) -> dict[str, bool]:
        raise NotImplementedError

    def task_privileged(self, physics) -> dict[str, np.ndarray]:
        return {}

    def check_substeps(self, physics) -> None:
        """Called every ``SUBSTEP_CHECK_EVERY`` substeps inside a control step, positions up to date."""

    def near_goal(self, physics) -> bool:
        """The task's work is close to done (an object over its goal): a failure label's fact, never scored."""
        raise NotImplementedError

    @property
    def root_entity(self):
        return self.scene.arena

    def action_spec(self, physics):
        return specs.BoundedArray((ACTION_DIM,), np.float32, -1.0, 1.0, name="action")

    # ----------------------------------------------------------------- composer callbacks
    def after_compile(self, physics, random_state):
        self.robot.after_compile(physics)
        self.scene.after_compile(physics)
        self._mask_cache = {}
        self._table_geoms = np.array([int(physics.bind(self.scene.arena.table_top).element_id)])

    def initialize_episode(self, physics, random_state):
        """The episode's counters and the robot's home pose; the episode lays out the trial next
        (``Episode.initialize``, the environment's hook after this one)."""
        self._reset_episode_state()
        self.robot.initialize_episode(physics)

    def before_step(self, physics, action, random_state):
        self.robot.set_action(physics, action)

    def advance(self, physics) -> None:
        """Integrate one control step: N_SUBSTEPS physics steps inside MuJoCo, with the actuator commands
        that ``before_step`` set. ``mj_step2`` first and ``mj_step1`` last (dm_control's split) leave
        positions, contacts and velocities consistent with the new state for ``evaluate`` and the
        observation. Raises ``dm_control.rl.control.PhysicsError`` when MuJoCo flags a divergence."""
        model, data = physics.model.ptr, physics.data.ptr
        every = self.SUBSTEP_CHECK_EVERY or N_SUBSTEPS
        warnings = data.warning.number          # a view: it follows MuJoCo's counters
        before = warnings[_DIVERGENCE_WARNINGS].copy()
        for _ in range(N_SUBSTEPS // every):
            mujoco.mj_step2(model, data)
            if every > 1:
                mujoco.mj_step(model, data, nstep=every - 1)
            mujoco.mj_step1(model, data)
            if self.SUBSTEP_CHECK_EVERY:
                self.check_substeps(physics)
        if (warnings[_DIVERGENCE_WARNINGS] > before).any():
            names = [mujoco.mjtWarning(w).name for w, b in zip(_DIVERGENCE_WARNINGS, before) if warnings[w] > b]
            raise control.PhysicsError(f"MuJoCo flagged {', '.join(names)} at t = {data.time:.4f} s: "
                                       "the simulation diverged")

    def after_step(self, physics, random_state):
        self.steps += 1
        self._prev_score = self.score
        flags = self.evaluate(physics)
        self.last_flags = flags
        for milestone in self.INFO.milestones:
            streak = self._streaks.get(milestone.name, 0) + 1 if flags.get(milestone.name) else 0
            self._streaks[milestone.name] = streak
            if streak >= milestone.hold_steps and milestone.name not in self.reached:
                self.reached[milestone.name] = self.steps
                self.score = max(self.score, milestone.score)

    def get_reward(self, physics):
        return self.score - self._prev_score

    def should_terminate_episode(self, physics):
        return self.score >= self.INFO.milestones[-1].score

    def get_discount(self, physics):
        return 0.0 if self.should_terminate_episode(physics) else 1.0

    def _reset_episode_state(self) -> None:
        self.steps = 0
        self.score = 0.0
        self._prev_score = 0.0
        self.reached: dict[str, int] = {}     # milestone -> control step at which it was verified
        self._streaks: dict[str, int] = {}
        self.last_flags: dict[str, bool] = {}

    # ----------------------------------------------------------------- observations and digests
    def object_pose(self, physics, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion (w, x, y, z) of a task object, free or static."""
        if name in self.scene.static_objects:
            body = self.scene.body_id(physics, self.scene.static_objects[name])
            data = physics.data.ptr
            return data.xpos[body].copy(), data.xquat[body].copy()
        adr, _ = self.scene.free_addresses(name)
        q = physics.data.ptr.qpos[adr:adr + 7]
        return q[0:3].copy(), q[3:7].copy()

    def object_addresses(self, name: str) -> tuple[int, int]:
        """(qpos address, dof address) of a free task object's joint: 7 qpos (xyz, wxyz), 6 dofs."""
        if name not in self.scene.task_objects:
            raise KeyError(f"{name!r} is not a free task object; free task objects: "
                           f"{', '.join(self.scene.task_objects)}")
        return self.scene.free_addresses(name)

    def set_object_pose(self, physics, name: str, pos, quat) -> None:
        """Put a free task object at ``pos`` with orientation ``quat`` (w, x, y, z), at rest."""
        adr, dof = self.object_addresses(name)
        data = physics.data.ptr
        data.qpos[adr:adr + 3] = pos
        data.qpos[adr + 3:adr + 7] = quat
        data.qvel[dof:dof + 6] = 0.0

    def privileged(self, physics) -> dict:
        out: dict = {"task": self.INFO.id}
        for name in self.scene.all_objects:
            pos, quat = self.object_pose(physics, name)
            out[f"{name}_pos"] = pos
            out[f"{name}_quat"] = quat
        out.update(self.task_privileged(physics))
        # The true proprio: a condition may add noise to the observed one, never to what experts read.
        out["proprio"] = self.robot.proprio(physics)
        return out

    def compute_layout_digest(self, physics) -> str:
        """sha256 of the task objects' poses (free and static, by name): equal across the conditions of
        one trial (the episode takes it right after the layout)."""
        h = hashlib.sha256()
        for name in sorted(self.scene.all_objects):
            pos, quat = self.object_pose(physics, name)
            h.update(name.encode())
            h.update(np.round(np.concatenate([pos, quat]), 12).astype("<f8").tobytes())
        return h.hexdigest()

    def final_state_digest(self, physics) -> str:
        model, data = physics.model.ptr, physics.data.ptr
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state = np.empty(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, data, state, spec)
        return hashlib.sha256(state.astype("<f8").tobytes()).hexdigest()

    # ----------------------------------------------------------------- contact helpers for evaluate()
    def _geom_mask(self, physics, geoms: np.ndarray) -> np.ndarray:
        """A boolean lookup over all geoms (cached per geom set): membership tests become indexing."""
        key = (id(geoms), len(geoms))
        cache = self.__dict__.setdefault("_mask_cache", {})
        if key not in cache:
            mask = np.zeros(physics.model.ptr.ngeom, bool)
            mask[np.asarray(geoms, int)] = True
            cache[key] = (geoms, mask)   # keep geoms alive so its id is not reused
        return cache[key][1]

    def contacts_between(self, physics, geoms_a: np.ndarray, geoms_b: np.ndarray) -> int:
        """Number of active contacts between two geom sets."""
        data = physics.data.ptr
        n = data.ncon
        if n == 0 or len(geoms_a) == 0 or len(geoms_b) == 0:
            return 0
        contact = data.contact
        g1 = contact.geom1
        g2 = contact.geom2
        a, b = self._geom_mask(physics, geoms_a), self._geom_mask(physics, geoms_b)
        return int(np.count_nonzero((a[g1] & b[g2]) | (a[g2] & b[g1])))

    def body_geoms(self, physics, entity) -> np.ndarray:
        """Collision geoms of an entity (the Scene's, cached there), the unit the contact tests count in."""
        return self.scene.body_geoms(physics, entity)

    def held_by_hand(self, physics, entity) -> bool:
        """At least two fingers touch the object (a pinch)."""
        geoms = self.body_geoms(physics, entity)
        touching = sum(self.contacts_between(physics, geoms, finger) > 0
                       for finger in self.robot.finger_geom_groups(physics))
        return touching >= 2

    def touches_hand(self, physics, entity) -> bool:
        return self.contacts_between(physics, self.body_geoms(physics, entity), self.robot.hand_geom_ids(physics)) > 0

    def touches_robot(self, physics, entity) -> bool:
        """Any part of the robot touches the object, arm links included: a milestone that says "released"
        asks for this to be False (an object pinned by the forearm is not released)."""
        return self.contacts_between(physics, self.body_geoms(physics, entity), self.robot.robot_geom_ids(physics)) > 0

    def table_geoms(self, physics) -> np.ndarray:
        return self._table_geoms

    def object_velocity(self, physics, name: str) -> np.ndarray:
        _, adr = self.object_addresses(name)
        return physics.data.ptr.qvel[adr:adr + 6].copy()
