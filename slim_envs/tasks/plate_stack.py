"""Stack the three plates.

Task:
    Three small plates (white, blue, sage) stand apart on the table. The robot must stack them: pick
    plates up one at a time and set each one nested into another, until all three form one stack.
    Any plate may be the bottom one and any order counts.

Randomizations (from the trial's layout seed):
    - plate positions uniform in a 0.44 x 0.24 m region in front of the robot, at least 0.17 m apart
      centre to centre (rejection sampling), so open fingers around one plate clear the others;
    - each plate's yaw uniform in [0, 2 pi) (the plates are round; yaw only turns their texture frame).

Success (milestones, latched over the episode):
    A plate is *nested* on another when it sits in the lower plate's rim the way the plates are built to
    stack: its centre within ``CENTRE_TOLERANCE`` of the lower plate's axis, its origin
    ``nest_offset`` (the floor height) above the lower plate's origin within ``HEIGHT_TOLERANCE``, both
    plates upright within ``TILT_TOLERANCE``, and touching. A plate leaning on another's rim is tilted
    and too high, so it is not nested. A stack is the bottom plate upright on the table with plates
    nested on it; it counts once no plate of it touches the robot (released: hand or arm) and all of them are at rest
    (speed < ``REST_SPEED``) for ``REST_STEPS`` consecutive control steps.
    - 0.5 ``two_stacked``: a stack of (at least) two plates;
    - 1.0 ``three_stacked``: one stack of all three plates.
"""
from __future__ import annotations

import math

import itertools

import numpy as np

from slim_envs.numerics import norm
from slim_envs.props import make_prop, prop_spec
from slim_envs.tasks.base import Milestone, TableTask, TaskInfo
from slim_envs.tasks.layout import place_on_table, sample_separated
from slim_envs.registry import register_task

PLATES = ("plate_a", "plate_b", "plate_c")
PLATE_COLORS = ("white", "blue", "sage")
REGION_LOW, REGION_HIGH = (-0.22, 0.32), (0.22, 0.56)
MIN_SEPARATION = 0.17        # m, centre to centre: a plate's 4.5 cm radius + the open fingers' 9.8 cm reach
CENTRE_TOLERANCE = 0.01      # m: the walls of nested plates leave ~2 mm play; 1 cm already means riding the wall
HEIGHT_TOLERANCE = 0.004     # m, around the nesting step (a plate on the lower rim sits ~1 cm too high)
TILT_TOLERANCE = np.radians(6.0)
TABLE_TOLERANCE = 0.003      # m: a bottom plate's origin is this close to the table top
REST_SPEED = 0.05            # m/s
REST_STEPS = 5               # 0.25 s at rest, so a plate passing through the nested pose does not count
# Contact tweaks on the plates' collision geoms (this task only):
# - torsional friction raised so a plate held at three points of its rim does not pivot in the grasp
#   (sliding friction stays the prop's own: low plate-on-plate, so a plate released a little off-centre
#   slides down the flared wall below into place instead of sticking on it; MuJoCo takes the larger
#   of two geoms' friction, so the fingers and the table still grip with their own 1.0);
# - stiffer, heavier-weighted contacts (solref/solimp, solmix over the other geom's 1): with the props'
#   soft (0.02, 2) a plate dropped 1-2 cm into another sank 3-6 mm into it, the squeezing fingers pressed
#   it 3 mm into the table and sank up to 9 mm into its rim.
PLATE_TORSIONAL_FRICTION = 0.03
PLATE_SOLREF = (0.01, 1.5)
PLATE_SOLIMP = (0.99, 0.999, 0.001)
PLATE_SOLMIX = 10.0
DEFAULT_POSES = ((-0.2, 0.45, 0.001), (0.0, 0.45, 0.001), (0.2, 0.45, 0.001))   # the model's qpos0


def up_axis(quat: np.ndarray) -> np.ndarray:
    """The body +z axis of a (w, x, y, z) quaternion, in the world frame."""
    w, x, y, z = quat
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


@register_task("plate_stack")
class PlateStack(TableTask):
    __doc__ = __doc__
    INFO = TaskInfo(
        id="plate_stack",
        instruction="stack the plates",
        horizon=600,
        milestones=(Milestone("two_stacked", 0.5, hold_steps=REST_STEPS),
                    Milestone("three_stacked", 1.0, hold_steps=REST_STEPS)),
    )
    MANIPULATED = PLATES

    def build_scene(self) -> None:
        self.plate_spec = prop_spec("plate")
        self.plates = {}
        # The prop's own friction (PropSpec.friction), with more torsional friction for the grasp.
        sliding, _, rolling = self.plate_spec.friction
        friction = (sliding, PLATE_TORSIONAL_FRICTION, rolling)
        for k, (name, color) in enumerate(zip(PLATES, PLATE_COLORS)):
            plate = make_prop("plate", model_name=name, color=color, friction=friction, solref=PLATE_SOLREF,
                              solimp=PLATE_SOLIMP, solmix=PLATE_SOLMIX)
            self.plates[name] = self.scene.add_object(name, plate)
            # Apart in the model's default pose too: physics.reset() puts every free body there before
            # the layout is applied, and three plates inside each other overflow the constraint arena.
            self.scene.frames[id(plate)].pos = DEFAULT_POSES[k]

    def initialize_layout(self, physics, rng: np.random.Generator) -> None:
        points = sample_separated(rng, len(PLATES), REGION_LOW, REGION_HIGH, MIN_SEPARATION)
        for name, xy in zip(PLATES, points):
            place_on_table(physics, self, name, xy, yaw=rng.uniform(0.0, 2 * np.pi))

    # ----------------------------------------------------------------- milestone geometry
    def _upright(self, quat: np.ndarray) -> bool:
        return bool(up_axis(quat)[2] > math.cos(TILT_TOLERANCE))

    def nested(self, physics, upper: str, lower: str) -> bool:
        """``upper`` sits in ``lower``'s rim as the plates stack (centred, one step up, flat, touching)."""
        up_pos, up_quat = self.object_pose(physics, upper)
        low_pos, low_quat = self.object_pose(physics, lower)
        rise = up_pos[2] - low_pos[2]
        return bool(norm(up_pos[:2] - low_pos[:2]) < CENTRE_TOLERANCE
                    and abs(rise - self.plate_spec.dims["nest_offset"]) < HEIGHT_TOLERANCE
                    and self._upright(up_quat) and self._upright(low_quat)
                    and self.contacts_between(physics, self.body_geoms(physics, self.plates[upper]),
                                              self.body_geoms(physics, self.plates[lower])) > 0)

    def on_table(self, physics, name: str) -> bool:
        pos, quat = self.object_pose(physics, name)
        return bool(pos[2] < TABLE_TOLERANCE and self._upright(quat)
                    and self.contacts_between(physics, self.body_geoms(physics, self.plates[name]),
                                              self.table_geoms(physics)) > 0)

    def settled(self, physics, name: str) -> bool:
        """Released (no part of the robot touches it, arm links included) and at rest."""
        return bool(not self.touches_robot(physics, self.plates[name])
                    and norm(self.object_velocity(physics, name)[:3]) < REST_SPEED)

    def tallest_stack(self, physics) -> int:
        """Plates in the tallest released, resting stack standing on the table (1: none nested on another,
        0: not even one plate released and at rest upright on the table)."""
        resting = {n for n in PLATES if self.settled(physics, n)}
        bottoms = {n for n in resting if self.on_table(physics, n)}
        nested = {(upper, lower) for upper, lower in itertools.permutations(PLATES, 2)
                  if upper in resting and self.nested(physics, upper, lower)}
        best = 1 if bottoms else 0
        for order in itertools.permutations(PLATES):
            if order[0] not in bottoms:
                continue
            height = 1
            while height < len(order) and (order[height], order[height - 1]) in nested:
                height += 1
            best = max(best, height)
        return best

    def evaluate(self, physics) -> dict[str, bool]:
        tallest = self.tallest_stack(physics)
        return {"two_stacked": tallest >= 2, "three_stacked": tallest >= len(PLATES)}

    def near_goal(self, physics) -> bool:
        """A plate is over another: within one plate radius of its centre horizontally and higher."""
        poses = [self.object_pose(physics, n)[0] for n in PLATES]
        return any(norm(a[:2] - b[:2]) < self.plate_spec.dims["radius"] and a[2] > b[2]
                   for a, b in itertools.permutations(poses, 2))

    def task_privileged(self, physics) -> dict[str, np.ndarray]:
        dims = self.plate_spec.dims
        return {"plate_radius": np.array([dims["radius"]]),
                "plate_height": np.array([dims["height"]]),
                "plate_nest_offset": np.array([dims["nest_offset"]])}
