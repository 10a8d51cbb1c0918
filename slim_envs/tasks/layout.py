"""Helpers for per-episode object placement (always from an explicit generator)."""
from __future__ import annotations

import math

import numpy as np

from slim_envs.numerics import norm, quat_mul, yaw_quat  # noqa: F401 - yaw_quat: the task files' import

MAX_TRIES = 1000


class PlacementError(RuntimeError):
    """No placement satisfied the constraints within MAX_TRIES draws."""


def sample_separated(rng: np.random.Generator, n: int, low, high, min_dist: float,
                     avoid: list[tuple[np.ndarray, float]] = ()) -> list[np.ndarray]:
    """``n`` points uniform in the box [low, high] at least ``min_dist`` apart and away from ``avoid``
    ((point, radius) pairs). Rejection sampling of the whole set, so the result depends only on ``rng``."""
    low, high = np.asarray(low, float), np.asarray(high, float)
    for _ in range(MAX_TRIES):
        pts = [rng.uniform(low, high) for _ in range(n)]
        ok = all(norm(pts[i] - pts[j]) >= min_dist for i in range(n) for j in range(i))
        ok = ok and all(norm(p - np.asarray(c)[:2]) >= r for p in pts for c, r in avoid)
        if ok:
            return pts
    raise PlacementError(f"could not place {n} objects {min_dist} m apart in {low}..{high} after {MAX_TRIES} tries")


def place_on_table(physics, task, name: str, xy, yaw: float = 0.0, z: float = 0.0,
                   base_quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    """Set a free object's pose: origin at (x, y, z) (z = 0 is resting on the table for props whose
    origin is their bottom), orientation = yaw about world z applied after ``base_quat``."""
    task.set_object_pose(physics, name, (xy[0], xy[1], z), quat_mul(yaw_quat(yaw), np.asarray(base_quat, float)))
