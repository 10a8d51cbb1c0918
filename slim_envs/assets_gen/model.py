"""What a prop family hands to the writer: visual parts, convex collision parts, mass, sites, dimensions."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from .geometry import box


@dataclass(frozen=True)
class VisualPart:
    name: str                 # "" for the main part (visual.obj), else visual_<name>.obj
    mesh: trimesh.Trimesh
    material: str             # key into materials.MATERIALS
    crease_deg: float = 35.0  # edges sharper than this stay sharp in the vertex normals


@dataclass(frozen=True)
class CollisionPart:
    mesh: trimesh.Trimesh
    # (centre xyz, half extents xyz) when the part is an axis-aligned box: props.py then uses MuJoCo's
    # box primitive (exact and cheaper than a mesh hull); the OBJ is still written for tools and tests.
    box: tuple | None = None


def box_part(lo, hi) -> CollisionPart:
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    centre = tuple(float(v) for v in (lo + hi) / 2)
    half = tuple(float(v) for v in (hi - lo) / 2)
    return CollisionPart(box(lo, hi), (centre, half))


@dataclass
class PropAsset:
    name: str
    doc: str                       # frame convention and what the prop is, copied into prop.json
    mass: float                    # kg, spread over the collision parts by volume
    visual: list
    collision: list
    sites: dict = field(default_factory=dict)   # name -> xyz in the prop frame ("center" is required)
    dims: dict = field(default_factory=dict)    # named dimensions tasks and experts may use (metres)
    static: bool = False           # True: attach fixed (no freejoint)
    graspable: bool = False        # True: torsional friction (condim 4) so pinch grasps do not spin
    colors: dict = field(default_factory=dict)  # optional named material variants for the main part
    friction: tuple | None = None  # (sliding, torsional, rolling) when not props.FRICTION
