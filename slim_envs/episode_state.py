"""The episode's one owner: which task, condition, seed stream and trial, their seeds, and the calls that
lay the trial out and perturb it.

``slim_envs.env.make`` builds the Scene, the task (which adds its objects to it) and an ``Episode``, which
applies the condition to the Scene before compilation. From then on the Episode is what everything reads
(``env.episode``): the evaluation runner and the demonstrations take the seeds they record from it, the
Gymnasium view its trial and instruction, the USD export its policy seed. Every reset it
- lays the task's objects out from the trial's layout seed (the task's ``initialize_layout`` hook) and
  takes the layout digest;
- calls each single condition's ``initialize_episode`` with that condition's perturbation stream;
and at every step it passes the observation through the conditions that act on observations, each with
the step's own generator. The seeds themselves are derived in ``slim_envs.protocol`` alone.

A composition ``a+b`` runs each part with the seeds it has alone (``protocol``'s rule), so its parts show
exactly what they show on their own.
"""
from __future__ import annotations

import mujoco
import numpy as np

from slim_envs import protocol


class Episode:
    """Task, condition, seed stream ("test", "val" or "demo") and trial of one environment, and their seeds.

    The task supplies hooks only (build, lay out, evaluate); the condition is data applied to the Scene.
    ``set_trial`` picks the trial every following reset replays (the compiled model is unchanged)."""

    def __init__(self, task, condition, *, trial: int = 0, stream: str = "test"):
        self.task = task
        self.condition = condition
        self.stream = protocol.check_name("seed stream", stream, protocol.SEED_STREAMS)
        self.trial = protocol.check_trial(trial)
        self.layout_digest = ""

    @classmethod
    def compose(cls, task_cls, condition, *, trial: int = 0, stream: str = "test") -> "Episode":
        """The composition root: the framework builds the Scene, the task adds its objects and hooks, and
        each single condition edits the Scene with its own scene seed (no trial in it: one compiled scene
        serves every trial)."""
        scene = task_cls.new_scene()
        episode = cls(task_cls(scene), condition, trial=trial, stream=stream)
        for part in condition.components:
            part.apply_to_scene(scene, np.random.default_rng(protocol.scene_seed(task_cls.INFO.id, part.name)))
        return episode

    # ----------------------------------------------------------------- what the episode is
    @property
    def scene(self):
        return self.task.scene

    @property
    def task_id(self) -> str:
        return self.task.INFO.id

    @property
    def condition_name(self) -> str:
        return self.condition.name

    @property
    def seeds(self) -> protocol.EpisodeSeeds:
        """The seeds of the selected trial (the episode record reports the same ones)."""
        return protocol.episode_seeds(self.task_id, self.trial, self.condition_name, self.stream)

    def part_seeds(self) -> list[tuple]:
        """(single condition, its seeds) for each condition applied: a composition's parts draw from the
        seeds they have alone."""
        return [(part, protocol.episode_seeds(self.task_id, self.trial, part.name, self.stream))
                for part in self.condition.components]

    @property
    def instruction(self) -> str:
        """This episode's instruction: the task's, unless a condition rewrote it (``language``)."""
        return self.scene.instruction

    def set_trial(self, trial: int) -> None:
        self.trial = protocol.check_trial(trial)

    def matches(self, task: str, condition: str) -> bool:
        return (task, condition) == (self.task_id, self.condition_name)

    # ----------------------------------------------------------------- composer hook (after the task's own)
    def initialize(self, physics, random_state=None) -> None:
        """Lay out the trial and perturb it: the environment's ``initialize_episode`` hook, run after the
        task reset its counters and the robot. ``random_state`` (composer's) is not used: every draw comes
        from the episode's seeds."""
        task, scene = self.task, self.scene
        task.initialize_layout(physics, np.random.default_rng(self.seeds.layout))
        mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
        self.layout_digest = task.compute_layout_digest(physics)
        scene.instruction, scene.episode = task.INFO.instruction, {}
        for part, seeds in self.part_seeds():
            part.initialize_episode(scene, physics, np.random.default_rng(seeds.perturbation))
        mujoco.mj_forward(physics.model.ptr, physics.data.ptr)

    def perturb_observation(self, obs: dict) -> dict:
        """What a learned policy sees: each condition that acts on observations, in order, with the step's
        own generator (its observation seed and the step index: the same bits whatever ran before and
        however many workers run)."""
        if not self.condition.acts_on_observation:
            return obs
        for part, seeds in self.part_seeds():
            if part.acts_on_observation:
                rng = np.random.default_rng([seeds.observation, self.task.steps])
                obs = part.perturb_observation(self.scene, obs, rng)
        return obs
