"""Plate: a small, light dish with a tall, thick, flared rim that the Jaco can pinch, and that stacks.

Why this shape (NOTES-robot.md: an 18 cm flat plate with a 1.5 cm rim failed to lift): the fingertips
open ~9-10 cm and give ~1 N m, so the plate is 12.5 cm across and 70 g, with a 2.5 cm tall, 8 mm thick
rim (horizontal thickness) that two fingertips can pinch with the thumb outside.

Stacking: the wall flares at `flare_deg` from vertical and the floor's top is `floor` above the table.
A plate set on another drops into the lower rim (the flare funnels it in) and its flat bottom lands
flat on the lower floor, exactly `floor` higher; the walls keep `stack_clearance` apart, so plates
never wedge cone-in-cone (which left them tilted and off-centre). Each plate's rim then stands
1.5 cm above the one below, clear for the fingers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import revolve, ring_segments
from .meshio import hull
from .model import CollisionPart, PropAsset, VisualPart


@dataclass(frozen=True)
class PlateParams:
    radius: float = 0.0625          # outer radius at the top of the rim (12.5 cm across)
    height: float = 0.025           # table to top of the rim
    wall: float = 0.008             # horizontal wall thickness
    floor: float = 0.015            # top of the floor above the table = the stacking step
    flare_deg: float = 36.0         # wall angle from vertical
    recess: float = 0.003           # visual hollow under the floor, inside the foot ring
    mass: float = 0.07
    segments: int = 16              # wall pieces around

    def __post_init__(self):
        if self.stack_clearance < 0.0015:
            raise ValueError("walls of stacked plates would touch: raise floor or flare_deg, or thin the wall")

    @property
    def tan(self) -> float:
        return float(np.tan(np.radians(self.flare_deg)))

    @property
    def foot_radius(self) -> float:
        return self.radius - self.height * self.tan

    @property
    def stack_clearance(self) -> float:
        """Radial gap between a stacked plate's outer wall and the inner wall below it."""
        chord = self.inner_r(self.floor) * (1 - np.cos(np.pi / self.segments))   # inner faces are chords
        return self.floor * self.tan - self.wall - chord

    def outer_r(self, z: float) -> float:
        return self.foot_radius + z * self.tan

    def inner_r(self, z: float) -> float:
        return self.outer_r(z) - self.wall


def _visual(p: PlateParams):
    lip = p.wall / 2
    top_z = p.height - lip
    arc = [(p.radius - lip + lip * np.cos(a), top_z + lip * np.sin(a)) for a in np.linspace(0, np.pi, 9)]
    bevel = 0.002
    ring_in = p.foot_radius - 0.006
    profile = ([(0.0, p.recess), (ring_in - 0.002, p.recess), (ring_in, 0.0), (p.foot_radius - bevel, 0.0),
                (p.foot_radius - bevel * 0.3, bevel * 0.3), (p.outer_r(bevel), bevel)]
               + [(p.outer_r(z), z) for z in np.linspace(bevel, top_z, 7)[1:-1]]
               + arc
               + [(p.inner_r(z), z) for z in np.linspace(top_z, p.floor + 0.002, 4)[1:]]
               + [(p.inner_r(p.floor) - 0.002, p.floor), (p.inner_r(p.floor) * 0.5, p.floor), (0.0, p.floor)])
    return revolve(np.array(profile), segments=48)


def _collision(p: PlateParams):
    """A solid base frustum up to the floor top (part 0), then the wall as convex pieces above it."""
    a = np.arange(p.segments) * (2 * np.pi / p.segments)
    ring = np.column_stack([np.cos(a), np.sin(a)])
    base = hull(np.vstack([np.column_stack([ring * p.foot_radius, np.zeros(p.segments)]),
                           np.column_stack([ring * p.outer_r(p.floor), np.full(p.segments, p.floor)])]))
    tier = ((p.inner_r(p.floor), p.floor), (p.outer_r(p.floor), p.floor),
            (p.inner_r(p.height), p.height), (p.outer_r(p.height), p.height))
    return [CollisionPart(base)] + [CollisionPart(m) for m in ring_segments([tier], p.segments)]


def build(p: PlateParams = PlateParams()) -> list:
    return [PropAsset(
        name="plate",
        doc=("Plate, axis +z; origin at the centre of the bottom (on the table), rim top at z = height. "
             "Collision: solid base up to the floor top (part 0) + flared wall pieces. Plates stack: one set "
             "on another lands flat on its floor, dims['nest_offset'] higher. The rim's mid-wall top circle "
             "has radius dims['rim_mid_radius']."),
        mass=p.mass,
        visual=[VisualPart("", _visual(p), "ceramic_white", crease_deg=40.0)],
        collision=_collision(p),
        sites={"center": (0.0, 0.0, p.height / 2), "top_center": (0.0, 0.0, p.floor)},
        dims={"radius": p.radius, "height": p.height, "wall": p.wall, "floor_z": p.floor,
              "foot_radius": p.foot_radius, "flare_deg": p.flare_deg, "nest_offset": p.floor,
              "rim_mid_radius": p.radius - p.wall / 2},
        graspable=True,
        colors={"white": "ceramic_white", "blue": "ceramic_blue", "sage": "ceramic_sage"},
    )]
