"""Bowl: a rounded ceramic bowl with a flat bottom and a rolled lip.

Collision is analytic: a flat bottom prism plus `segments x len(tier_breaks)-1` convex wall pieces that
follow the curved wall band by band (a single hull would fill the bowl in).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import disc_polygon, prism, revolve, ring_segments
from .model import CollisionPart, PropAsset, VisualPart


@dataclass(frozen=True)
class BowlParams:
    outer_radius: float = 0.085     # 17 cm across the rim
    height: float = 0.06            # table to top of the lip
    wall: float = 0.005
    bottom_thickness: float = 0.006
    flat_radius: float = 0.045      # radius of the flat outer bottom where the curved wall starts
    mass: float = 0.2
    segments: int = 16              # wall pieces around
    tier_breaks: tuple = (0.0, 0.35, 0.65, 1.0)  # wall bands (curve parameter), three convex tiers
    floor_clearance: float = 0.0005  # wall pieces stop this far above the table (fewer table contacts)


def _walls(p: BowlParams):
    """Outer and inner wall curves as functions of t in [0, 1] (quarter ellipses, vertical at the top)."""
    lip_z = p.height - p.wall / 2

    def outer(t):
        a = t * np.pi / 2
        return p.flat_radius + (p.outer_radius - p.flat_radius) * np.sin(a), lip_z * (1 - np.cos(a))

    def inner(t):
        a = t * np.pi / 2
        r_top = p.outer_radius - p.wall
        return (p.flat_radius + (r_top - p.flat_radius) * np.sin(a),
                p.bottom_thickness + (lip_z - p.bottom_thickness) * (1 - np.cos(a)))

    return outer, inner, lip_z


def _visual(p: BowlParams):
    outer, inner, lip_z = _walls(p)
    t = np.linspace(0.0, 1.0, 16)
    lip = [(p.outer_radius - p.wall / 2 + p.wall / 2 * np.cos(a), lip_z + p.wall / 2 * np.sin(a))
           for a in np.linspace(0.0, np.pi, 9)[1:-1]]
    profile = ([(0.0, 0.0), (p.flat_radius * 0.5, 0.0)] + [outer(x) for x in t] + lip
               + [inner(x) for x in t[::-1]] + [(p.flat_radius * 0.5, p.bottom_thickness), (0.0, p.bottom_thickness)])
    return revolve(np.array(profile), segments=40)


def _collision(p: BowlParams):
    outer, inner, _ = _walls(p)
    tiers = []
    for t0, t1 in zip(p.tier_breaks[:-1], p.tier_breaks[1:]):
        in1, out1 = inner(t1), outer(t1)
        if t1 == p.tier_breaks[-1]:     # square the top band off at the lip height
            in1, out1 = (in1[0], p.height), (out1[0], p.height)
        out0 = outer(t0)
        if t0 == 0.0:   # lift the lowest outer edge off the table so only the bottom prism touches it
            out0 = (out0[0], p.floor_clearance)
        tiers.append((inner(t0), out0, in1, out1))
    # Same angular phase as the wall pieces, so bottom and walls meet along shared chords.
    bottom = prism(disc_polygon(p.flat_radius, p.segments), 0.0, p.bottom_thickness)
    return [CollisionPart(bottom)] + [CollisionPart(m) for m in ring_segments(tiers, p.segments)]


def build(p: BowlParams = BowlParams()) -> list:
    return [PropAsset(
        name="bowl",
        doc=("Bowl, axis +z; origin at the centre of the flat bottom (on the table), rim at z = height. "
             "Collision: bottom prism (part 0) + wall pieces."),
        mass=p.mass,
        visual=[VisualPart("", _visual(p), "ceramic_blue", crease_deg=40.0)],
        collision=_collision(p),
        sites={"center": (0.0, 0.0, p.height / 2), "inside_bottom": (0.0, 0.0, p.bottom_thickness)},
        dims={"outer_radius": p.outer_radius, "inner_radius": p.outer_radius - p.wall, "height": p.height,
              "floor_z": p.bottom_thickness, "flat_radius": p.flat_radius},
    )]
