"""A condition is data applied to a scene, never a subclass of a task.

``apply_to_scene`` edits the MJCF model before it is compiled (textures, lights, extra props); it is
trial-independent (one compiled scene serves every trial), so its generator comes from
``stable_seed("scene", task, condition)``. ``initialize_episode`` edits the model fields and state of one
trial after the task objects are placed (which texture, which lights, where distractors go), drawing
from the trial's perturbation stream (``slim_envs.protocol.perturbation_seed``), so a condition can never
shift the task layout.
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
