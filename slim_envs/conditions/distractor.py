"""``distractor``: 2-5 task-irrelevant objects placed so they neither overlap nor crowd the task objects.

All distractor props are in the scene; each episode draws how many to use, which, and where (from the
perturbation stream). Unused ones are parked out of view with collisions off and gravity compensated.
Placement keeps a clearance from every task object's footprint (its horizontal radius in the compiled
model) and from each other, inside the reachable table region.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from slim_envs.conditions.base import Condition
from slim_envs.props import DISTRACTORS, make_prop
from slim_envs.tasks.layout import quat_mul, yaw_quat

PARK_ORIGIN = np.array([3.0, 3.0, 0.5])    # outside the room: never seen, never touched


@dataclasses.dataclass(frozen=True)
class DistractorCondition(Condition):
    props: tuple[str, ...] = DISTRACTORS
    count_range: tuple[int, int] = (2, 5)          # inclusive
    region_low: tuple[float, float] = (-0.38, 0.22)
    region_high: tuple[float, float] = (0.38, 0.72)
    clearance: float = 0.04                         # gap between footprints (m)
    max_tries: int = 2000

    def apply_to_scene(self, task, rng) -> None:
        task.distractors = {}
        for name in self.props:
            entity = make_prop(name, model_name=f"distractor_{name}")
            task.distractors[name] = (entity, task.attach_free(entity))

    def initialize_episode(self, task, physics, rng: np.random.Generator) -> None:
        model, data = physics.model.ptr, physics.data.ptr
        names = list(task.distractors)
        count = int(rng.integers(self.count_range[0], self.count_range[1] + 1))
        chosen = [names[i] for i in rng.choice(len(names), size=count, replace=False)]
        obstacles = [(task.object_pose(physics, n)[0][:2], task.footprint(physics, ent))
                     for n, ent in task.task_objects.items()]
        placed = []
        for k, name in enumerate(names):
            entity, frame = task.distractors[name]
            joint = physics.bind(frame.freejoint)
            adr, dof = int(joint.qposadr), int(joint.dofadr)
            geoms = task.body_geoms(physics, entity)
            body = int(physics.bind(frame).element_id)
            data.qvel[dof:dof + 6] = 0.0
            if name in chosen:
                radius = task.footprint(physics, entity)
                xy = self._free_spot(rng, radius, obstacles + placed)
                placed.append((xy, radius))
                data.qpos[adr:adr + 3] = (xy[0], xy[1], task.rest_height(physics, entity))
                data.qpos[adr + 3:adr + 7] = quat_mul(yaw_quat(rng.uniform(0, 2 * np.pi)), np.array([1.0, 0, 0, 0]))
                model.geom_contype[geoms] = 1
                model.geom_conaffinity[geoms] = 1
                model.body_gravcomp[body] = 0.0
            else:
                data.qpos[adr:adr + 3] = PARK_ORIGIN + np.array([0.4 * k, 0.0, 0.0])
                data.qpos[adr + 3:adr + 7] = (1.0, 0.0, 0.0, 0.0)
                model.geom_contype[geoms] = 0
                model.geom_conaffinity[geoms] = 0
                model.body_gravcomp[body] = 1.0

    def _free_spot(self, rng, radius: float, taken: list) -> np.ndarray:
        low, high = np.asarray(self.region_low), np.asarray(self.region_high)
        for _ in range(self.max_tries):
            xy = rng.uniform(low + radius, high - radius)
            if all(np.linalg.norm(xy - c) >= radius + r + self.clearance for c, r in taken):
                return xy
        raise RuntimeError("could not place a distractor clear of the task objects; the region is too crowded")


DISTRACTOR = DistractorCondition("distractor", "2-5 task-irrelevant objects placed clear of the task objects")
