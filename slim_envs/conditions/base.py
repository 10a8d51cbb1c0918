"""A condition is data applied to a scene, never a subclass of a task.

``apply_to_scene`` edits the MJCF model before it is compiled (textures, lights, extra props); it is
trial-independent (one compiled scene serves every trial), so its generator comes from
``EpisodeSeeds.scene`` (``slim_envs.protocol``). ``initialize_episode`` edits the model fields and state of
one trial after the task objects are placed (which texture, which lights, where distractors go), drawing
from the trial's perturbation stream (``EpisodeSeeds.perturbation``), so a condition can never shift the
task layout. The scene is edited through public hooks: ``task.arena.add_light``, ``task.attach_free``
(extra free bodies, kept in ``task.extra_objects``), the named MJCF materials and textures.

A condition registers in its own file, ``slim_envs/conditions/<name>.py``: ``register_condition(...)``.
"""
from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Condition:
    name: str
    description: str

    def apply_to_scene(self, task, rng: np.random.Generator) -> None:
        """Edit ``task.arena`` (MJCF) before compilation."""

    def initialize_episode(self, task, physics, rng: np.random.Generator) -> None:
        """Edit the physics state after the task layout is set."""
