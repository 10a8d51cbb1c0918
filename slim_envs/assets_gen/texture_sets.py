"""Which background textures belong to which set (plain data, cheap to import).

NOMINAL is what every nominal scene (and so every demonstration) uses; HELDOUT is only for the
`background` condition and never appears in a nominal scene.
"""
from __future__ import annotations

NOMINAL = {"table": "table_wood", "floor": "floor_concrete", "wall": "wall_plaster"}
HELDOUT = {
    "table": ("table_marble_white", "table_dark_wood", "table_checker", "table_fabric_blue", "table_tiles_teal",
              "table_concrete", "table_granite_black", "table_laminate_red", "table_terrazzo"),
    "floor": ("floor_parquet", "floor_checker_red", "floor_carpet_grey", "floor_slate", "floor_terrazzo",
              "floor_hex_tiles"),
    "wall": ("wall_brick", "wall_paint_green", "wall_stripes", "wall_concrete_blocks", "wall_dots",
             "wall_wood_panels"),
}
