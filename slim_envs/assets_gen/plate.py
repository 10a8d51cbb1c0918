"""Plate: a small, light side plate with a tall flared rim, sized for this hand, that stacks.

Why this shape (NOTES-robot.md: an 18 cm flat plate picked by its 1.5 cm rim failed): the Jaco's
fingertips open to ~10.8 cm between their inner faces and give ~1 N m. A plate pinched at one point of
its rim hangs from the pinch and swings 60-75 degrees (tried in MuJoCo with a 12.5 cm plate: 70 g at
6 cm is more torque than the fingertips' small contact patches resist). This plate is 9 cm across and
60 g, so the hand grasps it ACROSS, fingers open, thumb on one side and the two fingers on the other:
a three-point grasp through the centre of mass; squeezing the flared outer wall pushes the plate up
into the curled fingertips. In a mocap-hand check (fingers at 1 N m, 20 cm lift) this held with the
pinch site over the plate's centre `grasp_z` (7 mm) above the table across +-2 cm of sideways offset.
A rolled lip was tried and made it worse (the fingertips land on top of it).

Stacking: the wall flares at `flare_deg` from vertical and the floor's top is `floor` above the table.
A plate set on another drops into the lower rim (the flare funnels it in) and its flat bottom lands
flat on the lower floor, exactly `floor` higher; the walls keep `stack_clearance` apart, so plates
never wedge cone-in-cone (which left them tilted and off-centre), and plate-on-plate friction is 0.4.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import revolve, ring_segments
from .meshio import hull
from .model import CollisionPart, PropAsset, VisualPart


@dataclass(frozen=True)
class PlateParams:
    radius: float = 0.045           # outer radius at the top of the rim (9 cm across)
    height: float = 0.02            # table to top of the rim
    wall: float = 0.006             # horizontal wall thickness
    floor: float = 0.012            # top of the floor above the table = the stacking step
    flare_deg: float = 36.0         # wall angle from vertical
    recess: float = 0.002           # visual hollow under the floor, inside the foot ring
    grasp_z: float = 0.007          # pinch-site height for the across grasp (see the module docstring)
    mass: float = 0.06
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
               + [(p.outer_r(z), z) for z in np.linspace(bevel, top_z, 6)[1:-1]]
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
    wall = ((p.inner_r(p.floor), p.floor), (p.outer_r(p.floor), p.floor),
            (p.inner_r(p.height), p.height), (p.outer_r(p.height), p.height))
    return [CollisionPart(base)] + [CollisionPart(m) for m in ring_segments([wall], p.segments)]


def build(p: PlateParams = PlateParams()) -> list:
    return [PropAsset(
        name="plate",
        doc=("Plate, axis +z; origin at the centre of the bottom (on the table), rim top at z = height. "
             "Collision: solid base up to the floor top (part 0) + flared wall pieces. Plates stack: one set "
             "on another lands flat on its floor, dims['nest_offset'] higher. Grasp it across (fingers open), "
             "pinch site over the centre at z = dims['grasp_z']."),
        mass=p.mass,
        visual=[VisualPart("", _visual(p), "ceramic_white", crease_deg=40.0)],
        collision=_collision(p),
        sites={"center": (0.0, 0.0, p.height / 2), "top_center": (0.0, 0.0, p.floor)},
        dims={"radius": p.radius, "height": p.height, "wall": p.wall, "floor_z": p.floor,
              "foot_radius": p.foot_radius, "flare_deg": p.flare_deg, "nest_offset": p.floor,
              "rim_mid_radius": p.radius - p.wall / 2, "grasp_z": p.grasp_z},
        graspable=True,
        colors={"white": "ceramic_white", "blue": "ceramic_blue", "sage": "ceramic_sage"},
        # Glazed ceramic on ceramic. MuJoCo takes the larger friction of a pair, so this only lowers
        # plate-on-plate friction (fingers and table keep 1.0), and it lets a plate set up to 8 mm off
        # centre slide down the flare and land flat at 5 ms steps (at 1.0 it can perch tilted).
        friction=(0.4, 0.005, 0.0001),
    )]
