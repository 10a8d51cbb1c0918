"""Stacking block, whiteboard and whiteboard eraser (box-like props with box-primitive collision)."""
from __future__ import annotations

from dataclasses import dataclass

from .geometry import merge, rounded_box, transform
from .model import PropAsset, VisualPart, box_part


@dataclass(frozen=True)
class BlockParams:
    size: float = 0.045
    edge_radius: float = 0.004
    mass: float = 0.06


@dataclass(frozen=True)
class BoardParams:
    length: float = 0.30          # along x
    width: float = 0.22           # along y
    thickness: float = 0.015
    frame: float = 0.012          # aluminium frame width
    frame_proud: float = 0.0005   # frame top above the face (visual only; collision is flush)
    mass: float = 0.8


@dataclass(frozen=True)
class EraserParams:
    length: float = 0.10          # along x
    width: float = 0.05           # along y
    height: float = 0.03
    felt: float = 0.006           # felt pad thickness
    body: float = 0.012           # body thickness above the felt
    handle_length: float = 0.08
    handle_width: float = 0.03    # what the fingers close across (y)
    mass: float = 0.05


def _block(p: BlockParams) -> PropAsset:
    h = p.size / 2
    return PropAsset(
        name="block",
        doc="Cube with rounded edges; origin at its centre, faces axis-aligned. Colour variants red/green/blue.",
        mass=p.mass,
        visual=[VisualPart("", rounded_box((p.size,) * 3, p.edge_radius, 3), "block_red", 30.0)],
        collision=[box_part((-h, -h, -h), (h, h, h))],
        sites={"center": (0.0, 0.0, 0.0)},
        dims={"size": p.size},
        graspable=True,
        colors={"red": "block_red", "green": "block_green", "blue": "block_blue"},
    )


def _whiteboard(p: BoardParams) -> PropAsset:
    L, W, T, f = p.length, p.width, p.thickness, p.frame
    face = transform(rounded_box((L - 2 * f + 0.002, W - 2 * f + 0.002, T - 0.001), 0.0005, 1),
                     translation=(0, 0, (T - 0.001) / 2))
    bars = []
    for sx in (-1, 1):   # bars along y at both x ends, and along x at both y ends
        bars.append(transform(rounded_box((f, W, T + p.frame_proud), 0.002, 2),
                              translation=(sx * (L - f) / 2, 0, (T + p.frame_proud) / 2)))
    for sy in (-1, 1):
        bars.append(transform(rounded_box((L - 2 * f, f, T + p.frame_proud), 0.002, 2),
                              translation=(0, sy * (W - f) / 2, (T + p.frame_proud) / 2)))
    return PropAsset(
        name="whiteboard",
        doc=("Whiteboard lying flat, static; origin at the centre of its underside, writing face up at "
             "z = thickness, long side along x. dims['face_half'] is the writable area's half extents."),
        mass=p.mass,
        visual=[VisualPart("", face, "board_white", 30.0), VisualPart("frame", merge(bars), "aluminium", 30.0)],
        collision=[box_part((-L / 2, -W / 2, 0.0), (L / 2, W / 2, T))],
        sites={"center": (0.0, 0.0, T / 2), "face": (0.0, 0.0, T)},
        dims={"length": L, "width": W, "thickness": T, "surface_z": T,
              "face_half": [L / 2 - f, W / 2 - f]},
        static=True,
    )


def _eraser(p: EraserParams) -> PropAsset:
    L, W = p.length, p.width
    top_body = p.felt + p.body
    felt = transform(rounded_box((L, W, p.felt), 0.0015, 1), translation=(0, 0, p.felt / 2))
    body = transform(rounded_box((L, W, p.body), 0.003, 2), translation=(0, 0, p.felt + p.body / 2))
    handle_h = p.height - top_body
    handle = transform(rounded_box((p.handle_length, p.handle_width, handle_h + 0.003), 0.005, 3),
                       translation=(0, 0, top_body - 0.003 + (handle_h + 0.003) / 2))
    hl, hw = p.handle_length / 2, p.handle_width / 2
    return PropAsset(
        name="eraser",
        doc=("Whiteboard eraser, felt face down; origin at the centre of the felt face (z = 0), long axis "
             "along x, a 3 cm handle on top. Grasp it closing the fingers along y, pinch site at "
             "z = dims['grasp_z'] (the fingertips then hold the body and the handle's sides)."),
        mass=p.mass,
        visual=[VisualPart("", merge([body, handle]), "eraser_blue", 30.0), VisualPart("felt", felt, "felt", 30.0)],
        collision=[box_part((-L / 2, -W / 2, 0.0), (L / 2, W / 2, top_body)),
                   box_part((-hl, -hw, top_body), (hl, hw, p.height))],
        sites={"center": (0.0, 0.0, p.height / 2), "felt": (0.0, 0.0, 0.0), "handle": (0.0, 0.0, p.height)},
        # grasp_z: pinch-site height that held in a mocap-hand check (fingers closing along y around the
        # body; higher, the curling fingertips land on top of the handle and tip the eraser over).
        dims={"length": L, "width": W, "height": p.height, "handle_width": p.handle_width,
              "handle_length": p.handle_length, "felt_half": [L / 2, W / 2], "grasp_z": 0.012},
        graspable=True,
    )


def build(block: BlockParams = BlockParams(), board: BoardParams = BoardParams(),
          eraser: EraserParams = EraserParams()) -> list:
    return [_block(block), _whiteboard(board), _eraser(eraser)]
