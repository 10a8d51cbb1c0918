"""Stack the three blocks in the instructed order: blue at the bottom, red on it, green on top.

Task:
    Three 4.5 cm cubes (red, green, blue; 60 g each) stand on the table apart. The robot must put the red
    block on the blue one, then the green block on the red one, and let go of the stack.

    The order is fixed (and stated in the instruction) rather than "any block on any other": one goal per
    instruction keeps the demonstrations unimodal (the expert never picks an arbitrary order that a
    learned policy would have to guess) and makes the task test colour grounding. The milestones check
    exactly this order: a green block on the blue one scores nothing.

Randomizations (from the trial's layout seed):
    - the three block positions uniform in a 0.36 x 0.20 m region in front of the robot, pairwise at
      least MIN_SEPARATION apart (rejection sampling), so a hand can reach any block without hitting
      another;
    - each block's yaw uniform in [0, 2 pi) (the cube is symmetric under a quarter turn, so this covers
      every distinct pose); blocks stand on a face.

Success (milestones, latched over the episode; "A rests on B" and "stable" are defined below):
    - 0.5 ``red_on_blue``: the red block rests on the blue block, the blue block stands upright on the table,
      the red block (with whatever rests on it) is stable on the blue one, and no part of the robot touches
      either (released), for REST_STEPS consecutive control steps. Red on blue on top of green is not it;
    - 1.0 ``stack_complete``: the green block rests on the red block, the red block on the blue block,
      the blue block stands upright on the table, every level is stable, and no part of the robot touches
      any block (released), for REST_STEPS consecutive control steps.

    A rests on B when all of these hold:
      - A and B are in contact;
      - A stands on a face: its axis closest to world z is within MAX_TILT of it (a block leaning on
        another, one edge on the table, fails this and the height test);
      - A's bottom is at B's top: the height of A's centre above B's is one block size within
        HEIGHT_TOLERANCE;
      - A and B are at rest (linear speed below REST_SPEED).
    A level is stable when the centre of mass of the blocks it carries (A and everything on A) lies strictly
    inside the support polygon, the overlap of A's bottom face with B's top face (``slim_envs.tasks.support``):
    that is where a rigid stack tips, so every statically stable stack counts, whatever the blocks' yaws and
    offsets (for two aligned blocks: up to half an edge off-centre; a third block on top moves the joint
    centre of mass and the bound with it), and a block hanging past the tipping edge never does.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from slim_envs.numerics import norm
from slim_envs.props import make_prop, prop_spec
from slim_envs.tasks.base import Milestone, TableTask, TaskInfo
from slim_envs.tasks.support import horizontal_face, inside_margin, intersect
from slim_envs.tasks.layout import place_on_table, sample_separated
from slim_envs.registry import register_task

COLORS = ("red", "green", "blue")
STACK_ORDER = ("blue", "red", "green")   # bottom to top
REGION_LOW, REGION_HIGH = (-0.18, 0.33), (0.18, 0.53)
# Centre to centre, 7.5 cm between faces. The hand is ~9 cm wide across its closing axis but its fingers
# splay up to ~10 cm out along it, so a hand reaching down with its closing axis across the direction to
# the nearest block clears that block (the expert picks the face pair that allows this).
MIN_SEPARATION = 0.12
BLOCK_SIZE = prop_spec("block").dims["size"]
# Cubes resting face on face sit one size apart (contacts sink < 1 mm); 5 mm also accepts the 3.6 mm a
# cube's centre rises when tipped by MAX_TILT onto an edge, while a block leaning on the lower one (an edge
# on the table) or held above it is centimetres off.
HEIGHT_TOLERANCE = 0.005
MAX_TILT = np.deg2rad(10.0)
REST_SPEED = 0.05        # m/s
REST_STEPS = 5           # 0.25 s at rest, so a block bouncing through the pose does not count
# Wooden blocks are rigid: contact time constant 0.01 s (4 physics steps, as the hand's), critically
# damped, instead of the props' soft over-damped (0.02, 2). With the props' default the hand's 4 N m thumb
# sinks 7.5 mm into a held block; with this, < 3.5 mm, and a block resting on another sinks < 1 mm.
BLOCK_SOLREF = (0.01, 1.0)


@register_task("block_stack")
class BlockStack(TableTask):
    __doc__ = __doc__
    INFO = TaskInfo(
        id="block_stack",
        instruction="stack the red block on the blue block, then the green block on top",
        horizon=600,   # ~2x the expert's median episode (282 steps over trials 0-29)
        milestones=(Milestone("red_on_blue", 0.5, hold_steps=REST_STEPS),
                    Milestone("stack_complete", 1.0, hold_steps=REST_STEPS)),
    )
    COLOUR_NAMED = COLORS   # the instruction names the blocks by colour: appearance keeps their hues
    MANIPULATED = ("red", "green")

    def build_scene(self) -> None:
        self.blocks = {}
        for color in COLORS:
            block = make_prop("block", color=color, model_name=f"{color}_block", solref=BLOCK_SOLREF)
            self.blocks[color] = self.scene.add_object(color, block)

    def initialize_layout(self, physics, rng: np.random.Generator) -> None:
        points = sample_separated(rng, len(COLORS), REGION_LOW, REGION_HIGH, MIN_SEPARATION)
        for color, xy in zip(COLORS, points):
            place_on_table(physics, self, color, xy, yaw=rng.uniform(0.0, 2 * np.pi),
                           z=self.scene.rest_height(physics, self.blocks[color]))

    # ----------------------------------------------------------------- milestones
    def _upright(self, physics, color: str) -> bool:
        _, quat = self.object_pose(physics, color)
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, quat)
        # Row 2 holds each body axis's world-z component; a face is up when one of them is ~ +-1.
        return float(np.abs(mat.reshape(3, 3)[2]).max()) > math.cos(MAX_TILT)

    def _at_rest(self, physics, color: str) -> bool:
        return float(norm(self.object_velocity(physics, color)[:3])) < REST_SPEED

    def rests_on(self, physics, upper: str, lower: str) -> bool:
        """Block ``upper`` rests on block ``lower`` (see the module doc); says nothing about stability or
        the hand."""
        up_pos, _ = self.object_pose(physics, upper)
        low_pos, _ = self.object_pose(physics, lower)
        touching = self.contacts_between(physics, self.body_geoms(physics, self.blocks[upper]),
                                         self.body_geoms(physics, self.blocks[lower])) > 0
        return bool(touching and self._upright(physics, upper)
                    and abs(up_pos[2] - low_pos[2] - BLOCK_SIZE) < HEIGHT_TOLERANCE
                    and self._at_rest(physics, upper) and self._at_rest(physics, lower))

    def _face(self, physics, color: str):
        pos, quat = self.object_pose(physics, color)
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        return horizontal_face(pos, rot, BLOCK_SIZE / 2)

    def support_margin(self, physics, carried: tuple[str, ...], lower: str) -> float:
        """How far (m) the joint centre of mass of ``carried`` (the block on ``lower`` first, then what it
        carries) lies inside the overlap of that block's face with ``lower``'s: > 0 stable, <= 0 it tips."""
        data, model = physics.data.ptr, physics.model.ptr
        bodies = [self.scene.body_id(physics, self.blocks[c]) for c in carried]
        mass = sum(float(model.body_mass[b]) for b in bodies)
        com = [sum(float(model.body_mass[b]) * float(data.xipos[b, k]) for b in bodies) / mass for k in (0, 1)]
        return inside_margin(com, intersect(self._face(physics, carried[0]), self._face(physics, lower)))

    def evaluate(self, physics) -> dict[str, bool]:
        bottom, middle, top = STACK_ORDER
        released = {c: not self.touches_robot(physics, self.blocks[c]) for c in COLORS}
        base_on_table = (self.contacts_between(physics, self.body_geoms(physics, self.blocks[bottom]),
                                               self.table_geoms(physics)) > 0
                         and self._upright(physics, bottom))
        top_on = self.rests_on(physics, top, middle)
        # What the middle block carries: the top block too when it rests on it (its weight moves the joint
        # centre of mass the lower level must hold).
        carried = (middle, top) if top_on else (middle,)
        first = (base_on_table and self.rests_on(physics, middle, bottom)
                 and self.support_margin(physics, carried, bottom) > 0
                 and released[middle] and released[bottom])
        full = (first and top_on and self.support_margin(physics, (top,), middle) > 0 and released[top])
        return {"red_on_blue": bool(first), "stack_complete": bool(full)}

    def near_goal(self, physics) -> bool:
        """The red block is over the blue one: within one block size of its centre horizontally and above
        its top half."""
        red, blue = self.object_pose(physics, "red")[0], self.object_pose(physics, "blue")[0]
        return bool(norm(red[:2] - blue[:2]) < BLOCK_SIZE and red[2] > blue[2] + BLOCK_SIZE / 2)

    def task_privileged(self, physics) -> dict[str, np.ndarray]:
        # The stacking order as indices into COLORS (bottom first), so an expert need not parse the
        # instruction; the block edge for placement heights.
        return {"block_size": np.array([BLOCK_SIZE]),
                "stack_order": np.array([COLORS.index(c) for c in STACK_ORDER], float)}
