"""Put the carrot into the bowl.

Task:
    A carrot lies on the table beside a bowl. The robot must pick the carrot up and put it in the bowl.

Randomizations (from the trial's layout seed):
    - carrot position uniform in a 0.36 x 0.20 m region in front of the robot, yaw uniform in [0, pi);
    - bowl position uniform in the same region, at least 0.20 m from the carrot (rejection sampling).

Success (milestones, latched over the episode):
    - 0.5 ``carrot_grasped``: the carrot is pinched by at least two fingers, off the table
      (no table contact) and raised at least 3 cm above its resting height;
    - 1.0 ``carrot_in_bowl``: the bowl stands upright (its axis within MAX_BOWL_TILT of vertical: it
      can hold something), the carrot's centre is inside the bowl in the bowl's own frame (within the
      inner radius of its axis, above its floor and below its rim), the carrot touches the bowl, not the
      table, and no part of the robot (released: arm links count too), and is at rest (speed < 5 cm/s),
      for 5 consecutive control steps (0.25 s). A carrot on the base of an upturned bowl is not in it.
"""
from __future__ import annotations

import numpy as np

import math

import mujoco

from slim_envs.numerics import inverse_transform_points, norm
from slim_envs.props import make_prop, prop_spec
from slim_envs.tasks.base import Milestone, TableTask, TaskInfo
from slim_envs.tasks.layout import place_on_table, sample_separated
from slim_envs.registry import register_task

REGION_LOW, REGION_HIGH = (-0.18, 0.33), (0.18, 0.53)
MIN_SEPARATION = 0.20
LIFT_HEIGHT = 0.03
REST_SPEED = 0.05
REST_STEPS = 5          # 0.25 s in the bowl at rest, so a bounce does not count
CARROT_FRICTION = (1.5, 0.03, 0.0001)   # sliding, torsional (m), rolling
# Stiffer contact than the props' default (0.02, 2): with it the 4 N m thumb sank up to 16 mm into the
# root and pressed it 6 mm into the table (and a dropped carrot pushed the bowl 6 mm into it). solmix
# makes the carrot's values win against the fingers'.
CARROT_SOLREF = (0.01, 1.5)
CARROT_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
CARROT_SOLMIX = 10.0
_BOWL = prop_spec("bowl").dims
# The bowl holds what lies on its floor while the rim's lowest point stays above the floor's centre: tilted
# by t, the rim at the inner radius drops (height - floor_z) cos t - inner_radius sin t relative to the
# floor centre, which reaches 0 at tan t = (height - floor_z) / inner_radius (34 degrees). Beyond it the
# bowl pours out what it held; a bowl lying on its side rests at atan(height / (outer - flat radius)) = 56
# degrees and an upturned one at 180, so both fail.
MAX_BOWL_TILT = math.atan2(_BOWL["height"] - _BOWL["floor_z"], _BOWL["inner_radius"])


@register_task("carrot_in_bowl")
class CarrotInBowl(TableTask):
    __doc__ = __doc__
    INFO = TaskInfo(
        id="carrot_in_bowl",
        instruction="put the carrot in the bowl",
        horizon=300,
        milestones=(Milestone("carrot_grasped", 0.5), Milestone("carrot_in_bowl", 1.0, hold_steps=REST_STEPS)),
    )
    MANIPULATED = ("carrot",)

    def build_scene(self) -> None:
        self.carrot_spec = prop_spec("carrot")
        self.bowl_spec = prop_spec("bowl")
        # A two-point pinch of a round root can only resist it pivoting through torsional friction.
        self.carrot = self.scene.add_object("carrot", make_prop("carrot", friction=CARROT_FRICTION,
                                                                solref=CARROT_SOLREF, solimp=CARROT_SOLIMP,
                                                                solmix=CARROT_SOLMIX))
        self.bowl = self.scene.add_object("bowl", make_prop("bowl", solref=CARROT_SOLREF))

    def initialize_layout(self, physics, rng: np.random.Generator) -> None:
        (carrot_xy, bowl_xy) = sample_separated(rng, 2, REGION_LOW, REGION_HIGH, MIN_SEPARATION)
        # Lying on its side: origin on the axis, so it rests at z = radius (+1 mm so it settles, not pops).
        place_on_table(physics, self, "carrot", carrot_xy, yaw=rng.uniform(0.0, np.pi),
                       z=self.carrot_spec.dims["radius"] + 0.001)
        place_on_table(physics, self, "bowl", bowl_xy, yaw=rng.uniform(0.0, 2 * np.pi))

    def evaluate(self, physics) -> dict[str, bool]:
        carrot_pos, _ = self.object_pose(physics, "carrot")
        bowl_pos, _ = self.object_pose(physics, "bowl")
        carrot_geoms = self.body_geoms(physics, self.carrot)
        on_table = self.contacts_between(physics, carrot_geoms, self.table_geoms(physics)) > 0
        rest_z = self.carrot_spec.dims["radius"]
        grasped = (self.held_by_hand(physics, self.carrot) and not on_table
                   and carrot_pos[2] > rest_z + LIFT_HEIGHT)
        in_bowl = (self.bowl_upright(physics) and self.inside_bowl(physics, carrot_pos) and not on_table
                   and not self.touches_robot(physics, self.carrot)
                   and self.contacts_between(physics, carrot_geoms, self.body_geoms(physics, self.bowl)) > 0
                   and norm(self.object_velocity(physics, "carrot")[:3]) < REST_SPEED)
        return {"carrot_grasped": bool(grasped), "carrot_in_bowl": bool(in_bowl)}

    def bowl_upright(self, physics) -> bool:
        """The bowl's axis is within MAX_BOWL_TILT of world up."""
        _, quat = self.object_pose(physics, "bowl")
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        return bool(rot[8] > math.cos(MAX_BOWL_TILT))     # rot[8]: the bowl's z axis's world-z component

    def inside_bowl(self, physics, point) -> bool:
        """``point`` lies in the bowl's cavity, in the bowl's own frame: within the inner radius of its axis,
        above its floor and below its rim."""
        bowl_pos, quat = self.object_pose(physics, "bowl")
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        local = inverse_transform_points(np.asarray(point, float)[None] - bowl_pos, rot)[0]
        dims = self.bowl_spec.dims
        return bool(norm(local[:2]) < dims["inner_radius"] and dims["floor_z"] < local[2] < dims["height"])

    def near_goal(self, physics) -> bool:
        """The carrot's centre is over the bowl (within its outer radius of the bowl's origin, horizontally)."""
        carrot, bowl = self.object_pose(physics, "carrot")[0], self.object_pose(physics, "bowl")[0]
        return bool(norm(carrot[:2] - bowl[:2]) < self.bowl_spec.dims["outer_radius"])

    def task_privileged(self, physics) -> dict[str, np.ndarray]:
        return {"bowl_inner_radius": np.array([self.bowl_spec.dims["inner_radius"]]),
                "bowl_height": np.array([self.bowl_spec.dims["height"]])}
