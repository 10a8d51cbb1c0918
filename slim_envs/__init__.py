"""slim-bench: a reproducible dm_control tabletop manipulation benchmark.

    env = slim_envs.make("carrot_in_bowl", condition="nominal", trial=0)   # dm_env environment
    env = slim_envs.make_gym("carrot_in_bowl")                              # Gymnasium environment
    env = slim_envs.make_gym("carrot_in_bowl", cameras=["wrist"], image_size=128)   # other views

Headless rendering: MuJoCo needs a GL backend chosen before it is imported. When ``MUJOCO_GL`` is unset
we choose ``egl`` (Mesa's software EGL works without a display); ``slim-envs doctor`` reports which
backends work on this machine.
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from slim_envs.protocol import ALL_CONDITIONS, CONDITIONS, EXTENDED_GRID, PROTOCOL_VERSION, TASKS  # noqa: E402
from slim_envs.protocol import check_name as _check_name  # noqa: E402
from slim_envs.protocol import split_composition as _split_composition  # noqa: E402
from slim_envs import gym_ids as _gym_ids  # noqa: E402

# gymnasium.make("SlimBench/<task>-<condition>-v<protocol>") works after `import slim_envs` (see gym_ids).
_gym_ids.install()


def make(task: str, condition: str = "nominal", trial: int = 0, **opts):
    """A dm_env environment for (task, condition); ``trial`` picks the layout. See ``slim_envs.env.make``."""
    from slim_envs.env import make as _make   # local: `import slim_envs` stays cheap (no MuJoCo)
    return _make(task, condition, trial, **opts)


def make_gym(task: str, condition: str = "nominal", **opts):
    """A Gymnasium environment; ``reset(seed=i)`` plays trial i. Options: ``cameras`` (names from
    ``slim_envs.spec.CAMERAS``), ``image_size``, ``split``, ``render_mode``, ``scene_render_mode``; the
    defaults are the protocol's views. LeRobot's conventions (``info["is_success"]``, ``task_description``,
    ``max_episode_steps``) and vector envs: see ``slim_envs.gym_env``."""
    import gymnasium   # local: optional for dm_env users, and slow to import

    from slim_envs.gym_env import env_id, register, register_all   # local: needs gymnasium
    _check_name("task", task, TASKS)
    _split_composition(condition, ALL_CONDITIONS)   # a condition of either grid, or an a+b of them
    register_all()
    register(task, condition)
    return gymnasium.make(env_id(task, condition), **opts)


__all__ = ["ALL_CONDITIONS", "CONDITIONS", "EXTENDED_GRID", "PROTOCOL_VERSION", "TASKS", "make", "make_gym"]
