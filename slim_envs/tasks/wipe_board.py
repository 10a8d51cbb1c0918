"""Wipe the marks off the whiteboard.

Task:
    A whiteboard lies flat on the table with marker strokes drawn on it; an eraser lies on the table beside
    it. The robot must pick the eraser up by its handle and wipe the board clean with the felt face.

    The marks are a grid of small square cells on the writing face (thin visual geoms, no collision); a
    stroke is the set of cells within a pen's half-width of a random curve. Erasing is physical: a cell is
    erased when, at one of the erase checks (every ``ERASE_CHECK_SUBSTEPS`` physics substeps), the felt
    wipes the board and the cell is under the felt. The felt wipes when its face is the eraser face that
    faces the board (the felt normal is closer to the board's normal than any side's: an eraser on its side
    or on end never wipes) and it presses on the board with at least ``MIN_WIPE_WEIGHTS`` (4) times the
    eraser's weight (the hand pushes it down: a felt grazing the board, lying or sliding on it under its
    own weight or just set down on it does not wipe). A cell is under the felt when its centre, in the felt's frame, lies inside the felt rectangle
    and between ``FELT_CONTACT_TOL`` below the felt face and the felt's thickness above it (inside the
    felt's block: the soft felt sinks into the board by up to ~8 mm when pressed), so a tilted eraser
    only erases under the edge that touches. An erased cell becomes invisible (its geom's alpha is set to 0 in the compiled model), so the
    images show the progress a learned policy must see. Every episode reset redraws the marks.

Randomizations (from the trial's layout seed):
    - board centre uniform in a 0.08 x 0.04 m box in front of the robot, yaw uniform in +-0.15 rad (the
      board is static: its pose is set in the compiled model each episode);
    - marks: a rectangular region of the face (0.10-0.20 x 0.07-0.13 m, anywhere on the face), 2-4
      strokes in it, each a quadratic Bezier curve between random points with a random marker colour;
    - eraser on the table on a random side of the board (left or right), 0.23-0.27 m from the board
      centre along the board's long axis, within +-0.06 m along its short axis, yaw uniform in [0, pi).

Success (milestones, latched over the episode):
    - 0.5 ``eraser_grasped``: the eraser is pinched by at least two fingers, touches neither the table nor
      the board and is raised at least 2 cm above its resting height;
    - 1.0 ``board_wiped``: at least 90 % of the mark cells are erased.

Privileged observation (besides the eraser and whiteboard poses): ``erased_fraction`` (1,),
``mark_pos`` (N_CELLS, 3) world positions of every grid cell, ``mark_present`` (N_CELLS,) 1.0 where an
unerased mark is, ``board_surface_z`` (1,), ``board_face_half`` (2,), ``felt_half`` (2,).
"""
from __future__ import annotations


import mujoco
import numpy as np

from slim_envs.numerics import inverse_transform_points, rotate2, row_norms
from slim_envs.props import make_prop, prop_spec
from slim_envs.tasks.base import Milestone, TableTask, TaskInfo
from slim_envs.tasks.layout import place_on_table, yaw_quat
from slim_envs.registry import register_task

# Board placement (world frame, m / rad).
BOARD_CENTER_LOW, BOARD_CENTER_HIGH = (-0.04, 0.44), (0.04, 0.48)
BOARD_MAX_YAW = 0.15
# Eraser placement, in the board frame: |x| from the board centre, |y| offset (m).
ERASER_X_RANGE = (0.23, 0.27)
ERASER_Y_RANGE = (-0.06, 0.06)

# Mark grid: square cells on the writing face.
CELL_SIZE = 0.01                 # m, side of a mark cell
CELL_THICKNESS = 0.0003          # m, so the marks sit just on the face (no z-fighting, no shadow edge)
REGION_SIZE_LOW, REGION_SIZE_HIGH = (0.10, 0.07), (0.20, 0.13)   # x, y extents of the marked region (m)
STROKE_COUNT_RANGE = (2, 4)      # inclusive
STROKE_HALF_WIDTH = 0.007        # m, cells whose centre is this close to the curve are marked
STROKE_SAMPLES = 60              # points along each Bezier curve
MIN_MARK_CELLS = 30              # redraw a layout whose strokes marked fewer cells than this
MAX_DRAW_TRIES = 100
MARKER_COLORS = (                # whiteboard marker inks (rgb)
    (0.05, 0.05, 0.07),          # black
    (0.05, 0.20, 0.75),          # blue
    (0.80, 0.08, 0.08),          # red
    (0.05, 0.55, 0.20),          # green
)

# Erasing.
ERASE_CHECK_SUBSTEPS = 5         # physics substeps between erase checks (4 per control step)
FELT_CONTACT_TOL = 0.0015        # m: a cell counts as under the felt if the felt plane is this close to it
# The felt is the eraser's bottom block (prop.json collision_0, 18 mm thick; read from the compiled box): a
# cell deeper into it than its thickness would be behind the felt, so that is the upper bound of the
# felt-frame height of a cell under it (``felt_thickness``).
# Pressure: the felt-board contacts must carry at least this multiple of the eraser's own weight. An eraser
# lying (or pushed) flat on the board carries 1x; a load set down on a damped spring (the soft felt contact)
# peaks at most at twice its static value, so an eraser put down or dropped a few millimetres stays below
# 2x. 4x leaves a margin above that and asks for the hand to press the felt down; the expert presses with
# 7-20 N (14-40x) while it sweeps.
MIN_WIPE_WEIGHTS = 4.0
WIPED_FRACTION = 0.9
NEAR_WIPED_FRACTION = 0.5        # "close to done" for the failure label (never scored)

# Grasp milestone.
LIFT_HEIGHT = 0.02
HANDLE_FRICTION = (1.5, 0.03, 0.0001)   # sliding, torsional (m), rolling: the handle must not pivot in a pinch
FELT_FRICTION = (0.4, 0.005, 0.0001)    # felt on a whiteboard slides (it wins the contact by priority)
FELT_PRIORITY = 1
# Felt against the hand: the felt's soft board contact (solref 0.02, 2; it wins by priority) let the
# fingertips sink 8 mm into it. Explicit contact pairs give felt-hand contacts the hand's stiffness and a
# grasp's friction, while felt-board keeps its soft, sliding contact.
FELT_HAND_SOLREF = (0.01, 1.0)
FELT_HAND_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
FELT_HAND_FRICTION = (1.5, 1.5, 0.03, 0.0001, 0.0001)    # pair friction has 5 entries (condim 4 uses 3)


@register_task("wipe_board")
class WipeBoard(TableTask):
    __doc__ = __doc__
    INFO = TaskInfo(
        id="wipe_board",
        instruction="wipe the marks off the whiteboard",
        horizon=400,
        milestones=(Milestone("eraser_grasped", 0.5), Milestone("board_wiped", 1.0)),
    )
    MANIPULATED = ("eraser",)
    SUBSTEP_CHECK_EVERY = ERASE_CHECK_SUBSTEPS

    def build_scene(self) -> None:
        self.board_spec = prop_spec("whiteboard")
        self.eraser_spec = prop_spec("eraser")
        self.board = make_prop("whiteboard")
        self.scene.add_object("whiteboard", self.board, free=False)
        self.eraser = self.scene.add_object("eraser", make_prop("eraser"))
        felt, handle = self.eraser.collision_geoms      # prop.json: collision_0 the felt block, 1 the handle
        felt.friction, felt.priority = FELT_FRICTION, FELT_PRIORITY
        handle.friction = HANDLE_FRICTION
        self._felt_geom_el = felt
        for geom in self.robot.hand.mjcf_model.find_all("geom"):
            self.scene.arena.mjcf_model.contact.add("pair", geom1=felt, geom2=geom, condim=4, solref=FELT_HAND_SOLREF,
                                                    solimp=FELT_HAND_SOLIMP, friction=FELT_HAND_FRICTION)
        self._cell_xy = self._grid_cells()
        surface_z = self.board_spec.dims["surface_z"]
        self._cell_geom_els = [
            self.board.mjcf_model.worldbody.add(
                "geom", name=f"mark_{k}", type="box", pos=(x, y, surface_z + CELL_THICKNESS / 2),
                size=(CELL_SIZE / 2, CELL_SIZE / 2, CELL_THICKNESS / 2), rgba=(0, 0, 0, 0),
                contype=0, conaffinity=0, group=2, mass=0)
            for k, (x, y) in enumerate(self._cell_xy)]
        self._marked = np.zeros(len(self._cell_xy), bool)
        self._erased = np.zeros(len(self._cell_xy), bool)

    def _grid_cells(self) -> np.ndarray:
        """(N, 2) centres of the mark cells, in the board frame, tiling the writable face."""
        half = np.asarray(self.board_spec.dims["face_half"])
        counts = np.floor(2 * half / CELL_SIZE).astype(int)
        xs, ys = [(np.arange(n) - (n - 1) / 2) * CELL_SIZE for n in counts]
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    # ------------------------------------------------------------------ compile-time bindings
    def after_compile(self, physics, random_state):
        super().after_compile(physics, random_state)
        self._board_body = self.scene.body_id(physics, self.board)
        self._cell_geoms = np.array([int(physics.bind(g).element_id) for g in self._cell_geom_els])
        self._felt_geom = np.array([int(physics.bind(self._felt_geom_el).element_id)])
        self.felt_thickness = 2.0 * float(physics.model.ptr.geom_size[self._felt_geom[0], 2])   # a box: half sizes

    # ------------------------------------------------------------------ per episode
    def initialize_layout(self, physics, rng: np.random.Generator) -> None:
        model = physics.model.ptr
        board_xy = rng.uniform(BOARD_CENTER_LOW, BOARD_CENTER_HIGH)
        board_yaw = rng.uniform(-BOARD_MAX_YAW, BOARD_MAX_YAW)
        model.body_pos[self._board_body] = (board_xy[0], board_xy[1], 0.0)
        model.body_quat[self._board_body] = yaw_quat(board_yaw)

        self._draw_marks(model, rng)

        side = rng.choice((-1.0, 1.0))
        local = np.array([side * rng.uniform(*ERASER_X_RANGE), rng.uniform(*ERASER_Y_RANGE)])
        eraser_xy = board_xy + rotate2(local, board_yaw)
        # The eraser's origin is its felt face: it rests at z = 0 (+1 mm so it settles, not pops).
        place_on_table(physics, self, "eraser", eraser_xy, yaw=rng.uniform(0.0, np.pi), z=0.001)

    def _draw_marks(self, model, rng: np.random.Generator) -> None:
        """Pick the marked cells (strokes in a random region) and show them; every other cell is hidden."""
        half = np.asarray(self.board_spec.dims["face_half"]) - CELL_SIZE
        for _ in range(MAX_DRAW_TRIES):
            size = rng.uniform(REGION_SIZE_LOW, REGION_SIZE_HIGH)
            centre = rng.uniform(-half + size / 2, half - size / 2)
            lo, hi = centre - size / 2, centre + size / 2
            count = int(rng.integers(STROKE_COUNT_RANGE[0], STROKE_COUNT_RANGE[1] + 1))
            colour_of = np.full(len(self._cell_xy), -1)
            for _stroke in range(count):
                ends = rng.uniform(lo, hi, size=(3, 2))       # start, control point, end
                t = np.linspace(0.0, 1.0, STROKE_SAMPLES)[:, None]
                curve = (1 - t) ** 2 * ends[0] + 2 * (1 - t) * t * ends[1] + t ** 2 * ends[2]
                dist = row_norms(self._cell_xy[:, None, :] - curve[None]).min(axis=1)
                colour_of[dist < STROKE_HALF_WIDTH] = rng.integers(len(MARKER_COLORS))
            marked = colour_of >= 0
            if marked.sum() >= MIN_MARK_CELLS:
                break
        else:
            raise RuntimeError(f"could not draw {MIN_MARK_CELLS} mark cells in {MAX_DRAW_TRIES} tries")
        self._marked = marked
        self._erased = np.zeros_like(marked)
        rgba = np.zeros((len(marked), 4))
        rgba[marked, :3] = np.asarray(MARKER_COLORS)[colour_of[marked]]
        rgba[marked, 3] = 1.0
        model.geom_rgba[self._cell_geoms] = rgba

    # ------------------------------------------------------------------ erasing
    def check_substeps(self, physics) -> None:
        self.erase_under_felt(physics)

    def felt_on_board(self, physics) -> bool:
        return self.contacts_between(physics, self._felt_geom, self.body_geoms(physics, self.board)) > 0

    def felt_board_force(self, physics) -> float:
        """Total normal force (N) of the felt's contacts with the board."""
        model, data = physics.model.ptr, physics.data.ptr
        board = self._geom_mask(physics, self.body_geoms(physics, self.board))
        felt = int(self._felt_geom[0])
        wrench = np.zeros(6)
        total = 0.0
        for i in range(data.ncon):
            g1, g2 = int(data.contact.geom1[i]), int(data.contact.geom2[i])
            if (g1 == felt and board[g2]) or (g2 == felt and board[g1]):
                mujoco.mj_contactForce(model, data, i, wrench)
                total += float(wrench[0])
        return total

    def min_wipe_force(self, physics) -> float:
        """MIN_WIPE_WEIGHTS times the eraser's weight (N), from the compiled model."""
        body = self.scene.body_id(physics, self.eraser)
        model = physics.model.ptr
        return MIN_WIPE_WEIGHTS * float(model.body_subtreemass[body]) * float(-model.opt.gravity[2])

    def felt_faces_board(self, physics, rot: np.ndarray) -> bool:
        """The felt face is the eraser face turned to the board: the board's normal, in the eraser's frame,
        points most nearly along the felt's outward normal (-z) rather than along a side (+-x, +-y) or the
        top. For a tilt about one axis this is a tilt under 45 degrees."""
        data = physics.data.ptr
        board_up = data.xmat[self._board_body].reshape(3, 3)[:, 2]
        local = inverse_transform_points(board_up[None], rot)[0]       # the board normal in the eraser frame
        return bool(local[2] > abs(local[0]) and local[2] > abs(local[1]))

    def wiping(self, physics, rot: np.ndarray) -> bool:
        """The felt wipes: it touches the board, faces it and presses on it (see the module doc)."""
        return (self.felt_on_board(physics) and self.felt_faces_board(physics, rot)
                and self.felt_board_force(physics) >= self.min_wipe_force(physics))

    def erase_under_felt(self, physics) -> int:
        """Erase the marks under the felt if it wipes the board; returns how many were erased now."""
        remaining = np.flatnonzero(self._marked & ~self._erased)
        if remaining.size == 0 or not self.felt_on_board(physics):
            return 0
        felt_pos, felt_quat = self.object_pose(physics, "eraser")      # origin = felt face centre
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, felt_quat)
        rot = rot.reshape(3, 3)
        if not self.wiping(physics, rot):
            return 0
        data = physics.data.ptr
        half = np.asarray(self.eraser_spec.dims["felt_half"])
        # Cell centres on the face (geom_xpos is the box centre, half a thickness above the face).
        points = data.geom_xpos[self._cell_geoms[remaining]] - CELL_THICKNESS / 2 * data.xmat[self._board_body].reshape(3, 3)[:, 2]
        local = inverse_transform_points(points - felt_pos, rot)                # rows: cell positions in the felt frame
        under = ((np.abs(local[:, 0]) <= half[0]) & (np.abs(local[:, 1]) <= half[1])
                 & (local[:, 2] >= -FELT_CONTACT_TOL) & (local[:, 2] <= self.felt_thickness))
        hit = remaining[under]
        if hit.size:
            self._erased[hit] = True
            physics.model.ptr.geom_rgba[self._cell_geoms[hit], 3] = 0.0
        return int(hit.size)

    @property
    def erased_fraction(self) -> float:
        return float(self._erased.sum() / max(1, self._marked.sum()))

    # ------------------------------------------------------------------ milestones and privileged facts
    def evaluate(self, physics) -> dict[str, bool]:
        eraser_pos, _ = self.object_pose(physics, "eraser")
        geoms = self.body_geoms(physics, self.eraser)
        on_support = (self.contacts_between(physics, geoms, self.table_geoms(physics)) > 0
                      or self.contacts_between(physics, geoms, self.body_geoms(physics, self.board)) > 0)
        grasped = (self.held_by_hand(physics, self.eraser) and not on_support
                   and eraser_pos[2] > LIFT_HEIGHT)     # resting height is z = 0 (origin at the felt face)
        return {"eraser_grasped": bool(grasped), "board_wiped": self.erased_fraction >= WIPED_FRACTION}

    def near_goal(self, physics) -> bool:
        """At least NEAR_WIPED_FRACTION of the marks are erased."""
        return self.erased_fraction >= NEAR_WIPED_FRACTION

    def task_privileged(self, physics) -> dict[str, np.ndarray]:
        data = physics.data.ptr
        surface = data.xpos[self._board_body, 2] + self.board_spec.dims["surface_z"]
        return {"erased_fraction": np.array([self.erased_fraction]),
                "mark_pos": data.geom_xpos[self._cell_geoms].copy(),
                "mark_present": (self._marked & ~self._erased).astype(float),
                "board_surface_z": np.array([surface]),
                "board_face_half": np.asarray(self.board_spec.dims["face_half"], float),
                "felt_half": np.asarray(self.eraser_spec.dims["felt_half"], float)}
