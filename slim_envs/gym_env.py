"""Gymnasium view of the benchmark: ``reset(seed=i)`` plays trial i; ``reset()`` moves to the next trial.

Observation: dict with ``workspace_rgb``, ``wrist_rgb`` (uint8 224x224x3), ``proprio`` (float32) and
``instruction`` (text). The privileged dict (for experts/oracles) is in ``info["privileged"]``, with
``info["score"]`` and ``info["milestones"]``. ``terminated`` = full completion; ``truncated`` = horizon.
"""
from __future__ import annotations

import string

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from slim_envs.protocol import CONDITIONS, PROTOCOL_VERSION, TASKS
from slim_envs.spec import ACTION_DIM, IMAGE_SIZE, PROPRIO_DIM

PROPRIO_BOUND = 100.0
INSTRUCTION_CHARSET = string.ascii_letters + string.digits + " ,.'-"


def env_id(task: str, condition: str) -> str:
    return f"SlimBench/{task}-{condition}-v{PROTOCOL_VERSION}"


def register_all() -> None:
    """Register every (task, condition) with Gymnasium (idempotent), e.g. ``SlimBench/carrot_in_bowl-nominal-v1``."""
    for task in TASKS:
        for condition in CONDITIONS:
            if env_id(task, condition) not in gym.registry:
                gym.register(env_id(task, condition), entry_point="slim_envs.gym_env:SlimGymEnv",
                             kwargs={"task": task, "condition": condition})


class SlimGymEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, task: str, condition: str = "nominal", *, render_mode: str | None = "rgb_array",
                 image_size: int = IMAGE_SIZE, scene_render_mode: str = "fast", split: str = "test"):
        from slim_envs.env import make
        self._env = make(task, condition, 0, image_size=image_size, render_mode=scene_render_mode, split=split)
        self.render_mode = render_mode
        self._trial = -1
        img = spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
        self.observation_space = spaces.Dict({
            "workspace_rgb": img, "wrist_rgb": img,
            # Loose finite bounds: positions are metres near the table, joint angles radians from home
            # (joint speeds <= 0.84 rad/s cannot wind a joint past 100 rad within a horizon).
            "proprio": spaces.Box(-PROPRIO_BOUND, PROPRIO_BOUND, (PROPRIO_DIM,), np.float32),
            "instruction": spaces.Text(max_length=200, min_length=1, charset=INSTRUCTION_CHARSET),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self._last_obs = None

    @property
    def dm_env(self):
        return self._env

    def _split(self, obs: dict) -> tuple[dict, dict]:
        self._last_obs = obs
        public = {k: obs[k] for k in ("workspace_rgb", "wrist_rgb", "proprio", "instruction")}
        task = self._env.task
        info = {"privileged": obs["privileged"], "trial": self._trial, "score": task.score,
                "milestones": dict(task.reached)}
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
        if self._last_obs is None:
            return None
        return np.concatenate([self._last_obs["workspace_rgb"], self._last_obs["wrist_rgb"]], axis=1)

    def close(self):
        self._env.close()
