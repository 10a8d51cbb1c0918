"""Take the toast out of the toaster and put it on the plate.

Task:
    A toaster stands on the table with a slice of toast upright in its slot, the crust top sticking out
    above the toaster for the fingers (the slice's height less the slot's depth: 5 cm); a plate lies beside
    it. The robot must pull the toast up out of the slot and put it on the plate.

    The toaster is a heavy free body (1.6 kg, the asset's mass), not a fixed one: as a task object its pose
    is in the privileged observation and the layout digest, the distractor condition keeps clear of its
    footprint, and per-trial placement is an ordinary state edit. Far heavier than anything the hand lifts,
    it only shifts if the arm shoves it.

Randomizations (from the trial's layout seed):
    - toaster position uniform in a 0.30 x 0.12 m region in front of the robot, yaw uniform in [0, 2 pi)
      (the hand pinches the slice across its thickness from above, which works at any slot direction);
    - the toast stands in the slot, centred across it, shifted along it by up to +-1 cm;
    - plate position uniform in a 0.40 x 0.22 m region, its centre at least 0.23 m from the toaster's
      (clear of its footprint with room for the hand), yaw uniform.

Success (milestones, latched over the episode):
    - 0.5 ``toast_grasped``: the toast is pinched by at least two fingers, touches neither the table nor
      the toaster, and its lowest point is above the toaster's top face in the toaster's own frame (out of
      the slot, along the slot's axis however the toaster is tilted);
    - 1.0 ``toast_on_plate``: the toast touches the plate and nothing else (not the hand: released; not
      the table, the toaster or a distractor: supported by the plate alone, lying or leaning on it), and
      is at rest (speed < 5 cm/s, spin < 0.5 rad/s), for 5 consecutive control steps (0.25 s).
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from slim_envs.numerics import inverse_transform_points, norm, transform_points
from slim_envs.props import make_prop, prop_spec
from slim_envs.tasks.base import Milestone, TableTask, TaskInfo
from slim_envs.tasks.layout import PlacementError, place_on_table, sample_separated
from slim_envs.registry import register_task

TOASTER_LOW, TOASTER_HIGH = (-0.15, 0.40), (0.15, 0.52)
PLATE_LOW, PLATE_HIGH = (-0.20, 0.30), (0.20, 0.52)
MIN_SEPARATION = 0.23       # toaster footprint radius (0.13) + plate radius (0.045) + ~5 cm for the hand
# A toaster near the middle of its box can leave no room for the plate at MIN_SEPARATION (about 3% of the
# seeds, e.g. val trials 2 and 53); the toaster is then drawn again from the same generator. A layout
# whose plate fitted at the first toaster draw consumes exactly the draws it did before this rule.
TOASTER_DRAWS = 50
SLOT_SHIFT = 0.01           # m, the toast's random offset along the slot
SETTLE_GAP = 0.001          # m, the toast starts this far above the slot floor so it settles, not pops
REST_SPEED = 0.05           # m/s
REST_SPIN = 0.5             # rad/s
REST_STEPS = 5              # 0.25 s on the plate at rest, so a bounce does not count
# A three-point pinch of a thin slice resists it pivoting about the closing axis only through torsional
# friction; more sliding friction also keeps a slice dropped on the small plate from skidding off it.
TOAST_FRICTION = (1.5, 0.03, 0.0001)    # sliding, torsional (m), rolling
# Stiff contacts for the 30 g slice. With the props' soft default (0.02, 2) the closing fingertips (~20-40 N)
# sank 2 cm into the slice and drove it 2.3 cm into the toaster's slot floor, and the fingers closed past
# it; with these the slice sinks < 1 mm and the pinch holds. The damping ratio 2 (over-damped) keeps a slice
# landing on the plate from being launched off it (damping ratio 1 bounced one up at 1.9 m/s). solmix
# makes the slice's values, not the average with the other geom's, govern all its contacts.
TOAST_SOLREF = (0.005, 2.0)             # time constant (2 physics steps, MuJoCo's minimum), damping ratio
TOAST_SOLIMP = (0.95, 0.99, 0.001)
TOAST_SOLMIX = 1000.0


@register_task("toast_to_plate")
class ToastToPlate(TableTask):
    __doc__ = __doc__
    INFO = TaskInfo(
        id="toast_to_plate",
        instruction="take the toast out of the toaster and put it on the plate",
        horizon=300,
        milestones=(Milestone("toast_grasped", 0.5), Milestone("toast_on_plate", 1.0, hold_steps=REST_STEPS)),
    )
    MANIPULATED = ("toast",)

    def build_scene(self) -> None:
        self.toaster_spec = prop_spec("toaster")
        self.toast_spec = prop_spec("toast")
        self.plate_spec = prop_spec("plate")
        self.toaster = self.scene.add_object("toaster", make_prop("toaster"))
        self.toast = self.scene.add_object("toast", make_prop("toast", friction=TOAST_FRICTION, solref=TOAST_SOLREF,
                                                              solimp=TOAST_SOLIMP, solmix=TOAST_SOLMIX))
        self.plate = self.scene.add_object("plate", make_prop("plate"))
        self._toast_points_cache = None
        self._toaster_points_cache = None

    # ------------------------------------------------------------------ layout
    def initialize_layout(self, physics, rng: np.random.Generator) -> None:
        for draw in range(TOASTER_DRAWS):
            toaster_xy = rng.uniform(TOASTER_LOW, TOASTER_HIGH)
            try:
                (plate_xy,) = sample_separated(rng, 1, PLATE_LOW, PLATE_HIGH, 0.0,
                                               avoid=[(toaster_xy, MIN_SEPARATION)])
                break
            except PlacementError:
                if draw == TOASTER_DRAWS - 1:
                    raise
        toaster_yaw = rng.uniform(0.0, 2 * np.pi)
        shift = rng.uniform(-SLOT_SHIFT, SLOT_SHIFT)
        place_on_table(physics, self, "toaster", toaster_xy, yaw=toaster_yaw)
        # The slice stands in the slot with its width along the slot (toaster +x) and its bottom on the floor.
        slot_dir = np.array([math.cos(toaster_yaw), math.sin(toaster_yaw)])
        floor_z = self.toaster_spec.sites["slot_floor"][2]
        place_on_table(physics, self, "toast", toaster_xy + shift * slot_dir, yaw=toaster_yaw,
                       z=floor_z + self.toast_spec.dims["height"] / 2 + SETTLE_GAP)
        place_on_table(physics, self, "plate", plate_xy, yaw=rng.uniform(0.0, 2 * np.pi))

    # ------------------------------------------------------------------ milestones
    def toast_lowest_z(self, physics) -> float:
        """World height of the toast's lowest collision point."""
        pos, quat = self.object_pose(physics, "toast")
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        return float(transform_points(self._toast_points(physics), rot)[:, 2].min() + pos[2])

    def _toast_points(self, physics) -> np.ndarray:
        """The toast's collision points in its own frame (fixed by the model: computed once)."""
        if self._toast_points_cache is None:
            self._toast_points_cache = self.scene.collision_points(physics, self.toast)
        return self._toast_points_cache

    def toaster_top_z(self, physics) -> float:
        """World height of the toaster's highest collision point (its top face when it stands upright; a
        tilted toaster's raised corner otherwise)."""
        pos, quat = self.object_pose(physics, "toaster")
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        return float(transform_points(self._toaster_points(physics), rot)[:, 2].max() + pos[2])

    def _toaster_points(self, physics) -> np.ndarray:
        if self._toaster_points_cache is None:
            self._toaster_points_cache = self.scene.collision_points(physics, self.toaster)
        return self._toaster_points_cache

    def out_of_slot(self, physics) -> bool:
        """Every toast collision point lies above the toaster's top face, measured along the toaster's own
        up axis (for an upright toaster: the toast's lowest point above its top)."""
        toaster_pos, toaster_quat = self.object_pose(physics, "toaster")
        toast_pos, toast_quat = self.object_pose(physics, "toast")
        toaster_rot, toast_rot = np.empty(9), np.empty(9)
        mujoco.mju_quat2Mat(toaster_rot, toaster_quat)
        mujoco.mju_quat2Mat(toast_rot, toast_quat)
        world = transform_points(self._toast_points(physics), toast_rot) + toast_pos
        local = inverse_transform_points(world - toaster_pos, toaster_rot)
        return bool(local[:, 2].min() > self.toaster_spec.dims["height"])

    def evaluate(self, physics) -> dict[str, bool]:
        toast = self.body_geoms(physics, self.toast)
        table = self.table_geoms(physics)
        toaster = self.body_geoms(physics, self.toaster)
        plate = self.body_geoms(physics, self.plate)
        on_table = self.contacts_between(physics, toast, table) > 0
        in_toaster = self.contacts_between(physics, toast, toaster) > 0
        out_of_slot = self.out_of_slot(physics)
        grasped = self.held_by_hand(physics, self.toast) and not on_table and not in_toaster and out_of_slot
        vel = self.object_velocity(physics, "toast")
        at_rest = norm(vel[:3]) < REST_SPEED and norm(vel[3:]) < REST_SPIN
        touching_plate = self.contacts_between(physics, toast, plate)
        touching_anything = self._contacts_of(physics, toast)
        on_plate = touching_plate > 0 and touching_anything == touching_plate and at_rest
        return {"toast_grasped": bool(grasped), "toast_on_plate": bool(on_plate)}

    @staticmethod
    def _contacts_of(physics, geoms: np.ndarray) -> int:
        """Number of active contacts involving any of ``geoms`` (with anything)."""
        data = physics.data.ptr
        n = data.ncon
        if n == 0:
            return 0
        return int(np.count_nonzero(np.isin(data.contact.geom1[:n], geoms) | np.isin(data.contact.geom2[:n], geoms)))

    def near_goal(self, physics) -> bool:
        """The toast's centre is over the plate: within the plate's radius plus half the slice's width of
        the plate's centre, horizontally, and out of the slot."""
        toast, plate = self.object_pose(physics, "toast")[0], self.object_pose(physics, "plate")[0]
        reach = self.plate_spec.dims["radius"] + self.toast_spec.dims["width"] / 2
        return bool(norm(toast[:2] - plate[:2]) < reach and self.out_of_slot(physics))

    def task_privileged(self, physics) -> dict[str, np.ndarray]:
        return {"toaster_top_z": np.array([self.toaster_top_z(physics)]),
                "toast_lowest_z": np.array([self.toast_lowest_z(physics)]),
                "toast_height": np.array([self.toast_spec.dims["height"]]),
                "plate_height": np.array([self.plate_spec.dims["height"]])}
