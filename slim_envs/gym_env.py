"""Gymnasium view of the benchmark: ``reset(seed=i)`` plays trial i; ``reset()`` moves to the next trial.

Observation: dict with one uint8 (S, S, 3) view per camera (``workspace_rgb``, ``wrist_rgb`` by default;
``cameras=`` and ``image_size=`` choose, the defaults are the protocol's 224 px pair), ``proprio``
(float32) and ``instruction`` (text). ``terminated`` = full completion; ``truncated`` = horizon.

It follows LeRobot's env conventions, so LeRobot-style evaluation loops run on it unchanged:
- ``info["is_success"]`` on every reset and step: True once the trial's score is 1 (the task completed);
- ``env.task_description``: the instruction (also ``envs.call("task_description")`` on a vector env);
- the registration's ``max_episode_steps`` is the task's horizon (Gymnasium's TimeLimit truncates at the
  same step the environment itself does);
- ``gymnasium.vector.SyncVectorEnv`` / ``AsyncVectorEnv`` (or ``gymnasium.make_vec``) play the same
  episodes as sequential runs: ``reset(seed=s)`` on a vector of n envs plays trials s .. s+n-1. With
  MUJOCO_GL=egl, AsyncVectorEnv needs ``context="spawn"`` (EGL hangs after a fork; a forked worker is
  refused with that advice, see ``slim_envs.rendering.forked_gl_error``).
``info`` also carries ``privileged`` (object poses, for experts/oracles), ``trial``, ``score`` and
``milestones`` (the milestones reached so far, with the step each was first verified).
"""
from __future__ import annotations

import string
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import shared_memory as _shared_memory

from slim_envs.protocol import COMPOSE, CONDITIONS, EXTENDED_GRID, FULL_SCORE, PROTOCOL_VERSION, TASKS
from slim_envs.spec import ACTION_DIM, CAMERAS, CONTROL_HZ, IMAGE_SIZE, PROPRIO_DIM, view_key
from slim_envs.tasks import get_task_class

PROPRIO_BOUND = 100.0
INSTRUCTION_CHARSET = string.ascii_letters + string.digits + " ,.'-"
RENDER_MODES = ("rgb_array",)


def env_id(task: str, condition: str) -> str:
    """``SlimBench/<task>-<condition>-v2``; a composition's ``+`` is spelled ``.`` (Gymnasium ids allow
    no ``+``): ``SlimBench/carrot_in_bowl-background.lighting-v2``."""
    return f"SlimBench/{task}-{condition.replace(COMPOSE, '.')}-v{PROTOCOL_VERSION}"


def register(task: str, condition: str) -> None:
    """Register one (task, condition) with Gymnasium (idempotent), with the task's horizon as
    ``max_episode_steps`` and the TaskDescription wrapper outermost."""
    if env_id(task, condition) not in gym.registry:
        gym.register(env_id(task, condition), entry_point="slim_envs.gym_env:SlimGymEnv",
                     kwargs={"task": task, "condition": condition},
                     max_episode_steps=get_task_class(task).INFO.horizon,
                     additional_wrappers=(TASK_DESCRIPTION_SPEC,))


def register_all() -> None:
    """Register every (task, condition) of both grids (idempotent), e.g. ``SlimBench/carrot_in_bowl-nominal-v3``;
    other compositions register when ``slim_envs.make_gym`` first asks for them."""
    for task in TASKS:
        for condition in CONDITIONS + EXTENDED_GRID:
            register(task, condition)


class SlimGymEnv(gym.Env):
    metadata = {"render_modes": list(RENDER_MODES), "render_fps": CONTROL_HZ}

    def __init__(self, task: str, condition: str = "nominal", *, render_mode: str | None = "rgb_array",
                 image_size: int = IMAGE_SIZE, cameras=CAMERAS, scene_render_mode: str = "fast",
                 split: str = "test"):
        from slim_envs.env import make   # local: registering the ids must not load MuJoCo
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: {', '.join(RENDER_MODES)} or None")
        self._env = make(task, condition, 0, image_size=image_size, cameras=cameras,
                         render_mode=scene_render_mode, split=split)
        self.render_mode = render_mode
        self._trial = -1
        size = self._env.image_size
        img = spaces.Box(0, 255, (size, size, 3), np.uint8)
        self._view_keys = tuple(view_key(c) for c in self._env.cameras)
        self.observation_space = spaces.Dict({
            **{key: img for key in self._view_keys},
            # Loose finite bounds: positions are metres near the table, joint angles radians from home
            # (joint speeds <= 0.84 rad/s cannot wind a joint past 100 rad within a horizon).
            "proprio": spaces.Box(-PROPRIO_BOUND, PROPRIO_BOUND, (PROPRIO_DIM,), np.float32),
            "instruction": InstructionSpace(max_length=200, min_length=1, charset=INSTRUCTION_CHARSET),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self._last_obs = None

    @property
    def dm_env(self):
        return self._env

    @property
    def task_description(self) -> str:
        """The instruction of the task (LeRobot's name for it)."""
        return self._env.episode.instruction

    @property
    def cameras(self) -> tuple[str, ...]:
        return self._env.cameras

    def _split(self, obs: dict) -> tuple[dict, dict]:
        self._last_obs = obs
        public = {k: obs[k] for k in (*self._view_keys, "proprio", "instruction")}
        task = self._env.task
        info = {"privileged": obs["privileged"], "trial": self._env.episode.trial, "score": task.score,
                "is_success": bool(task.score >= FULL_SCORE), "milestones": dict(task.reached)}
        return public, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._trial = int(seed) if seed is not None else self._trial + 1
        if self._trial < 0:
            raise ValueError(f"seed (the trial index) must be >= 0, got {seed}")
        self._env.set_trial(self._trial)
        ts = self._env.reset()
        return self._split(ts.observation)

    def step(self, action):
        ts = self._env.step(action)
        obs, info = self._split(ts.observation)
        terminated = bool(ts.last() and ts.discount == 0.0)
        truncated = bool(ts.last() and not terminated)
        return obs, float(ts.reward or 0.0), terminated, truncated, info

    def render(self):
        """The views side by side (workspace | wrist by default), as of the last reset or step."""
        if self._last_obs is None or self.render_mode is None:
            return None
        return np.concatenate([self._last_obs[key] for key in self._view_keys], axis=1)

    def close(self):
        self._env.close()


class TaskDescription(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Outermost wrapper of a made env: ``env.task_description`` without ``env.unwrapped`` (Gymnasium's
    wrappers do not forward attributes)."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    @property
    def task_description(self) -> str:
        return self.env.get_wrapper_attr("task_description")


TASK_DESCRIPTION_SPEC = gym.envs.registration.WrapperSpec(
    "TaskDescription", "slim_envs.gym_env:TaskDescription", {})


class InstructionSpace(spaces.Text):
    """The instruction's space: a ``Text`` that AsyncVectorEnv's shared memory carries correctly.

    Gymnasium 1.4 reads a ``Text`` out of the shared observation buffer once, when the vector env is
    built, as a tuple of strings, so every later reset and step would report that first (empty) text. This
    subclass reads it as ``SharedText``, a view decoded on access, as the image arrays beside it are."""


class SharedText(Sequence):
    """The texts of n environments in a shared buffer of character indices (gymnasium's ``Text`` layout:
    ``max_length`` int32 per text, padded with ``len(charset)``), decoded when read. A deepcopy (what
    AsyncVectorEnv returns unless ``copy=False``) is a plain tuple of strings."""

    def __init__(self, space: spaces.Text, buffer, n: int):
        self._codes = np.frombuffer(buffer.get_obj(), dtype=np.int32).reshape(n, space.max_length)
        self._chars = space.character_list

    def __len__(self) -> int:
        return self._codes.shape[0]

    def __getitem__(self, index):
        if isinstance(index, slice):
            return tuple(self[i] for i in range(*index.indices(len(self))))
        return "".join(self._chars[c] for c in self._codes[index] if c < len(self._chars))

    def __deepcopy__(self, memo) -> tuple[str, ...]:
        return tuple(self)

    def __eq__(self, other) -> bool:
        return isinstance(other, Sequence) and tuple(self) == tuple(other)

    def __repr__(self) -> str:
        return f"SharedText({tuple(self)!r})"


@_shared_memory.read_from_shared_memory.register(InstructionSpace)
def _read_instructions(space: InstructionSpace, shared_memory, n: int = 1) -> SharedText:
    return SharedText(space, shared_memory, n)


# Importing this module means Gymnasium is wanted: its ids are registered here, once the module is whole
# (slim_envs.gym_ids' hook fires while this module's own ``import gymnasium`` runs, too early to do it).
register_all()
