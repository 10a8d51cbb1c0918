"""Carrot: a tapered orange root with shallow growth rings and a green leafy top (visual only)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import merge, revolve, rot, sweep, transform
from .meshio import hull
from .model import CollisionPart, PropAsset, VisualPart


@dataclass(frozen=True)
class CarrotParams:
    length: float = 0.12        # crown to tip
    radius: float = 0.018       # max radius (3.6 cm diameter), just below the crown: the pinch needs the
                                # fingertips below the root's equator, so it must stand tall enough
    crown_depth: float = 0.006  # rounded shoulder at the thick end
    taper_power: float = 0.35   # < 1 keeps the profile concave (one convex solid); small keeps the middle
                                # thick enough (~2.2 cm) for the Jaco's three-finger pinch
    tip_radius: float = 0.0015
    mass: float = 0.046
    leaf_count: int = 7
    leaf_length: float = 0.045
    leaf_spread_deg: float = 12.0  # small, so leaves barely dip below the root when it lies down
    seed: int = 7


def _profile(p: CarrotParams, n_cap: int = 6, n_taper: int = 22) -> np.ndarray:
    """(r, z) from the crown pole (z = -L/2) to the tip pole (z = +L/2)."""
    z0 = -p.length / 2
    cap_t = np.linspace(0.0, 1.0, n_cap + 1)[1:]
    cap = [(p.radius * np.sin(t * np.pi / 2),
            z0 + p.crown_depth * (1 - np.cos(t * np.pi / 2))) for t in cap_t]
    s = np.linspace(0.0, 1.0, n_taper + 1)[1:]
    span = p.length - p.crown_depth - p.tip_radius
    taper = [(max(p.radius * (1 - t) ** p.taper_power, p.tip_radius), z0 + p.crown_depth + span * t) for t in s]
    return np.array([(0.0, z0)] + cap + taper + [(0.0, p.length / 2)])


def _rings(p: CarrotParams, rng: np.random.Generator):
    """Radial factor with a few partial grooves and a gentle wobble, like a real root's surface."""
    zs = rng.uniform(-p.length * 0.4, p.length * 0.4, size=9)
    phases = rng.uniform(0, 2 * np.pi, size=9)
    depths = rng.uniform(0.03, 0.07, size=9)
    wobble = rng.uniform(0, 2 * np.pi)

    def radial(theta, z):
        f = 1.0 + 0.02 * np.cos(2 * theta + wobble + 20 * z)
        for zk, ph, d in zip(zs, phases, depths):
            f -= d * np.exp(-((z - zk) / 0.0018) ** 2) * (0.5 + 0.5 * np.cos(theta - ph))
        return f

    return radial


def _leaves(p: CarrotParams, rng: np.random.Generator):
    x0 = -p.length / 2
    parts = []
    for k in range(p.leaf_count):
        az = 2 * np.pi * k / p.leaf_count + rng.uniform(-0.3, 0.3)
        tilt = np.radians(p.leaf_spread_deg) * rng.uniform(0.5, 1.0)
        length = p.leaf_length * rng.uniform(0.75, 1.0)
        t = np.linspace(0.0, 1.0, 9)
        direction = np.array([-np.cos(tilt), np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az)])
        start = np.array([x0 + 0.003, 0.004 * np.cos(az), 0.004 * np.sin(az)])
        droop = np.outer(t ** 2, [0.0, np.cos(az), np.sin(az)]) * 0.004     # leaves arch outward
        path = start + np.outer(t * length, direction) + droop
        stalk_r = 0.0018 * (1 - 0.6 * t)
        parts.append(sweep(path, stalk_r, segments=8))
        # A flat feathery blade on the outer half of each stalk.
        bt = np.linspace(0.0, 1.0, 7)
        sideways = np.array([0.0, np.cos(az), np.sin(az)])
        blade_path = path[4] + np.outer(bt * length * 0.55, direction) + np.outer(bt ** 2, sideways) * 0.003
        blade_r = 0.0055 * np.sin(np.pi * (0.08 + 0.84 * bt))
        parts.append(sweep(blade_path, blade_r, segments=8, squash=(1.0, 0.22)))
    return merge(parts)


def build(p: CarrotParams = CarrotParams()) -> list:
    rng = np.random.default_rng(p.seed)
    to_x = rot("y", np.pi / 2)  # revolve axis +z -> long axis +x (crown at -x, tip at +x)
    profile = _profile(p)
    body = transform(revolve(profile, segments=28, radial=_rings(p, rng)), to_x)
    leaves = _leaves(p, rng)
    coarse = revolve(_profile(p, n_cap=3, n_taper=10), segments=16)
    collision = [CollisionPart(hull(transform(coarse, to_x).vertices))]
    return [PropAsset(
        name="carrot",
        doc=("Carrot root along +x (crown with leaves at -x, tip at +x); origin at the middle of the root's "
             "length on its axis. The leaves are visual only; collision is one convex hull of the root."),
        mass=p.mass,
        visual=[VisualPart("", body, "carrot", crease_deg=50.0), VisualPart("leaves", leaves, "carrot_leaf", 60.0)],
        collision=collision,
        sites={"center": (0.0, 0.0, 0.0)},
        dims={"length": p.length, "radius": p.radius},
        graspable=True,
    )]
