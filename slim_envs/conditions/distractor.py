"""``distractor``: 2-5 task-irrelevant objects placed so they neither overlap nor crowd the task objects.

All distractor props are in the scene; each episode draws how many to use, which, and where (from the
perturbation stream). Unused ones are parked out of view with collisions off and gravity compensated.
Placement keeps a clearance from every task object's outline (the convex hull of its collision geometry
in the table plane, so a long whiteboard or a toaster keeps its real shape) and from each other, inside
the visible table region in front of the robot.
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from slim_envs.numerics import norm, row_dots, row_norms
from slim_envs.conditions.base import Condition
from slim_envs.registry import register_condition
from slim_envs.props import DISTRACTORS, make_prop
from slim_envs.numerics import quat_mul, yaw_quat

PARK_ORIGIN = np.array([3.0, 3.0, 0.5])    # outside the room: never seen, never touched


@dataclasses.dataclass(frozen=True)
class DistractorCondition(Condition):
    props: tuple[str, ...] = DISTRACTORS
    count_range: tuple[int, int] = (2, 5)          # inclusive

    range_units: ClassVar[dict[str, str]] = {"count": "objects"}

    def ranges(self) -> dict[str, tuple]:
        return {**super().ranges(), "props": f"{len(self.props)} kinds"}
    region_low: tuple[float, float] = (-0.45, 0.18)   # visible table area in front of the robot base
    region_high: tuple[float, float] = (0.45, 0.78)
    clearance: float = 0.04                         # gap between footprints (m)
    max_tries: int = 2000

    def apply_to_scene(self, scene, rng) -> None:
        for name in self.props:
            scene.attach_free(extra_name(name), make_prop(name, model_name=extra_name(name)))

    def initialize_episode(self, scene, physics, rng: np.random.Generator) -> None:
        model, data = physics.model.ptr, physics.data.ptr
        names = list(self.props)
        count = int(rng.integers(self.count_range[0], self.count_range[1] + 1))
        chosen = [names[i] for i in rng.choice(len(names), size=count, replace=False)]
        hulls = [convex_hull_2d(scene.world_outline(physics, ent)) for ent in scene.all_objects.values()]
        placed = []
        for k, name in enumerate(names):
            entity, _ = scene.extra_objects[extra_name(name)]
            adr, dof = scene.free_addresses(extra_name(name))
            geoms = scene.body_geoms(physics, entity)
            body = scene.body_id(physics, entity)
            data.qvel[dof:dof + 6] = 0.0
            if name in chosen:
                radius = scene.footprint(physics, entity)
                xy = self._free_spot(rng, radius, hulls, placed)
                placed.append((xy, radius))
                data.qpos[adr:adr + 3] = (xy[0], xy[1], scene.rest_height(physics, entity))
                data.qpos[adr + 3:adr + 7] = quat_mul(yaw_quat(rng.uniform(0, 2 * np.pi)), np.array([1.0, 0, 0, 0]))
                model.geom_contype[geoms] = 1
                model.geom_conaffinity[geoms] = 1
                model.body_gravcomp[body] = 0.0
            else:
                data.qpos[adr:adr + 3] = park_position(k)
                data.qpos[adr + 3:adr + 7] = (1.0, 0.0, 0.0, 0.0)
                model.geom_contype[geoms] = 0
                model.geom_conaffinity[geoms] = 0
                model.body_gravcomp[body] = 1.0

    def _free_spot(self, rng, radius: float, hulls: list[np.ndarray], placed: list) -> np.ndarray:
        low, high = np.asarray(self.region_low), np.asarray(self.region_high)
        for _ in range(self.max_tries):
            xy = rng.uniform(low + radius, high - radius)
            if (all(distance_to_polygon(xy, hull) >= radius + self.clearance for hull in hulls)
                    and all(norm(xy - c) >= radius + r + self.clearance for c, r in placed)):
                return xy
        raise RuntimeError("could not place a distractor clear of the task objects; the region is too crowded")


def extra_name(prop: str) -> str:
    """The name of a distractor prop in the scene (``scene.extra_objects``) and in the MJCF."""
    return f"distractor_{prop}"


def park_position(k: int) -> np.ndarray:
    return PARK_ORIGIN + np.array([0.4 * k, 0.0, 0.0])


def convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of 2-D points (monotone chain)."""
    pts = np.unique(np.round(np.asarray(points, float), 6), axis=0)
    if len(pts) <= 2:
        return pts

    def turn(o, a, b):   # z of the 2-D cross product (a - o) x (b - o)
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and turn(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def distance_to_polygon(point: np.ndarray, hull: np.ndarray) -> float:
    """0 inside a convex CCW polygon, else the distance to its boundary."""
    if len(hull) == 1:
        return float(norm(point - hull[0]))
    edges = np.roll(hull, -1, axis=0) - hull
    rel = point - hull
    if len(hull) >= 3 and np.all(edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] >= 0):
        return 0.0
    t = np.clip(row_dots(rel, edges) / row_dots(edges, edges), 0.0, 1.0)
    return float(np.min(row_norms(rel - t[:, None] * edges)))


DISTRACTOR = register_condition(DistractorCondition(
    "distractor", "2-5 task-irrelevant objects placed clear of the task objects"))
