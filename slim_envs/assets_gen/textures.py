"""Background textures: a nominal set and a held-out set for the `background` condition.

The held-out textures are never used by the nominal scene (and so never by the demonstrations).
Each texture is 256x256 RGB, drawn from a seed derived from its name (crc32), encoded by OpenCV's PNG
writer (no timestamps or other metadata), and listed with its set in textures/index.json.
"""
from __future__ import annotations

import json
import zlib
from pathlib import Path

import cv2
import numpy as np

from . import patterns as pt
from .texture_sets import HELDOUT, NOMINAL

SIZE = 256
PNG_LEVEL = 6     # zlib level: 9 is 13x slower for 7% smaller files

# name -> pattern(rng, size). Colours are RGB in [0, 1].
GREYS = [(0.45, 0.45, 0.45), (0.75, 0.75, 0.72), (0.3, 0.28, 0.26)]
RECIPES = {
    # nominal
    "table_wood": lambda r, s: pt.wood(r, s, (0.78, 0.60, 0.40), (0.60, 0.42, 0.25), planks=4),
    "floor_concrete": lambda r, s: pt.concrete(r, s, (0.55, 0.55, 0.53)),
    "wall_plaster": lambda r, s: pt.speckled(r, s, (0.86, 0.84, 0.79), amount=0.06),
    # held-out tables
    "table_marble_white": lambda r, s: pt.marble(r, s, (0.92, 0.92, 0.90), (0.45, 0.45, 0.48)),
    "table_dark_wood": lambda r, s: pt.wood(r, s, (0.36, 0.22, 0.13), (0.18, 0.10, 0.06), planks=5, grain=12),
    "table_checker": lambda r, s: pt.checker(r, s, (0.92, 0.92, 0.92), (0.12, 0.12, 0.12), n=8),
    "table_fabric_blue": lambda r, s: pt.fabric(r, s, (0.20, 0.30, 0.62), (0.32, 0.44, 0.75)),
    "table_tiles_teal": lambda r, s: pt.tiles(r, s, [(0.10, 0.55, 0.55), (0.14, 0.60, 0.58)], (0.9, 0.9, 0.88)),
    "table_concrete": lambda r, s: pt.concrete(r, s, (0.62, 0.60, 0.58), speckle=0.2),
    "table_granite_black": lambda r, s: pt.chips(r, s, (0.12, 0.12, 0.13), GREYS, count=900, r=(0.8, 2.2)),
    "table_laminate_red": lambda r, s: pt.speckled(r, s, (0.70, 0.15, 0.14), amount=0.1),
    "table_terrazzo": lambda r, s: pt.chips(r, s, (0.88, 0.85, 0.80),
                                            [(0.85, 0.45, 0.35), (0.3, 0.5, 0.55), (0.4, 0.4, 0.4)]),
    # held-out floors
    "floor_parquet": lambda r, s: pt.wood(r, s, (0.70, 0.48, 0.28), (0.50, 0.32, 0.18), planks=8, grain=6,
                                          vertical=True),
    "floor_checker_red": lambda r, s: pt.checker(r, s, (0.75, 0.12, 0.12), (0.95, 0.93, 0.88), n=6),
    "floor_carpet_grey": lambda r, s: pt.speckled(r, s, (0.40, 0.42, 0.46), amount=0.35, cells=64),
    "floor_slate": lambda r, s: pt.tiles(r, s, [(0.25, 0.27, 0.30), (0.32, 0.33, 0.35), (0.22, 0.22, 0.25)],
                                         (0.12, 0.12, 0.12), n=3, grout_w=0.02, jitter=0.1, stagger=True),
    "floor_terrazzo": lambda r, s: pt.chips(r, s, (0.55, 0.57, 0.60),
                                            [(0.9, 0.9, 0.9), (0.2, 0.2, 0.2), (0.7, 0.6, 0.4)], count=500,
                                            r=(1.0, 3.5)),
    "floor_hex_tiles": lambda r, s: pt.hexagons(r, s, [(0.85, 0.85, 0.82), (0.20, 0.35, 0.55)], (0.3, 0.3, 0.3)),
    # held-out walls
    "wall_brick": lambda r, s: pt.brick(r, s, (0.62, 0.28, 0.20), (0.78, 0.76, 0.72)),
    "wall_paint_green": lambda r, s: pt.speckled(r, s, (0.40, 0.62, 0.45), amount=0.05),
    "wall_stripes": lambda r, s: pt.stripes(r, s, (0.90, 0.85, 0.65), (0.80, 0.72, 0.50), n=8, line=(0.6, 0.3, 0.3)),
    "wall_concrete_blocks": lambda r, s: pt.tiles(r, s, [(0.60, 0.60, 0.60), (0.56, 0.56, 0.57)], (0.42, 0.42, 0.42),
                                                  grout_w=0.015, stagger=True),
    "wall_dots": lambda r, s: pt.dots(r, s, (0.25, 0.30, 0.50), (0.92, 0.80, 0.30), n=6),
    "wall_wood_panels": lambda r, s: pt.wood(r, s, (0.55, 0.40, 0.28), (0.40, 0.27, 0.17), planks=6, grain=10,
                                             vertical=True),
}


def seed_of(name: str) -> int:
    return zlib.crc32(name.encode())


def render(name: str, size: int = SIZE) -> np.ndarray:
    """The texture `name` as uint8 RGB (size, size, 3)."""
    img = RECIPES[name](np.random.default_rng(seed_of(name)), size)
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)


def png_bytes(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, PNG_LEVEL])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def write_all(folder: Path) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name in sorted(RECIPES):
        (folder / f"{name}.png").write_bytes(png_bytes(render(name)))
    index = {"nominal": NOMINAL, "heldout": {k: list(v) for k, v in HELDOUT.items()}, "size": SIZE}
    (folder / "index.json").write_text(json.dumps(index, indent=1, sort_keys=True) + "\n", newline="\n")
