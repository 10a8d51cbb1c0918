"""Named MJCF materials for prop parts: rgba plus MuJoCo's specular/shininess/reflectance."""
from __future__ import annotations

# name: (rgba, specular, shininess, reflectance). Reflectance stays 0: the protocol's fast render mode
# turns reflections off, and nominal renders should look the same with or without it.
MATERIALS = {
    "carrot": ((0.93, 0.45, 0.10, 1.0), 0.25, 0.35, 0.0),
    "carrot_leaf": ((0.25, 0.58, 0.17, 1.0), 0.15, 0.25, 0.0),
    "ceramic_blue": ((0.55, 0.72, 0.86, 1.0), 0.6, 0.7, 0.0),
    "ceramic_white": ((0.93, 0.93, 0.90, 1.0), 0.6, 0.7, 0.0),
    "ceramic_sage": ((0.62, 0.74, 0.60, 1.0), 0.6, 0.7, 0.0),
    "chrome": ((0.78, 0.80, 0.83, 1.0), 0.9, 0.9, 0.0),
    "toaster_red": ((0.78, 0.11, 0.12, 1.0), 0.6, 0.7, 0.0),
    "black_plastic": ((0.08, 0.08, 0.09, 1.0), 0.3, 0.4, 0.0),
    "slot_dark": ((0.03, 0.03, 0.03, 1.0), 0.0, 0.0, 0.0),
    "toast_face": ((0.89, 0.72, 0.45, 1.0), 0.05, 0.1, 0.0),
    "toast_crust": ((0.55, 0.31, 0.12, 1.0), 0.1, 0.2, 0.0),
    "block_red": ((0.82, 0.13, 0.13, 1.0), 0.3, 0.4, 0.0),
    "block_green": ((0.15, 0.62, 0.22, 1.0), 0.3, 0.4, 0.0),
    "block_blue": ((0.14, 0.32, 0.80, 1.0), 0.3, 0.4, 0.0),
    "board_white": ((0.97, 0.97, 0.97, 1.0), 0.4, 0.6, 0.0),
    "aluminium": ((0.70, 0.71, 0.73, 1.0), 0.7, 0.6, 0.0),
    "felt": ((0.20, 0.20, 0.22, 1.0), 0.0, 0.0, 0.0),
    "eraser_blue": ((0.12, 0.35, 0.70, 1.0), 0.3, 0.5, 0.0),
    "mug_yellow": ((0.95, 0.77, 0.18, 1.0), 0.5, 0.6, 0.0),
    "can_red": ((0.75, 0.05, 0.08, 1.0), 0.8, 0.8, 0.0),
    "can_silver": ((0.80, 0.80, 0.82, 1.0), 0.9, 0.9, 0.0),
    "banana": ((0.96, 0.83, 0.25, 1.0), 0.2, 0.3, 0.0),
    "banana_tip": ((0.30, 0.22, 0.10, 1.0), 0.1, 0.2, 0.0),
    "apple_red": ((0.70, 0.08, 0.10, 1.0), 0.5, 0.6, 0.0),
    "stem_brown": ((0.35, 0.22, 0.10, 1.0), 0.1, 0.2, 0.0),
    "duck_yellow": ((1.00, 0.85, 0.10, 1.0), 0.5, 0.6, 0.0),
    "duck_orange": ((1.00, 0.45, 0.05, 1.0), 0.4, 0.5, 0.0),
    "sponge_yellow": ((0.98, 0.86, 0.35, 1.0), 0.0, 0.0, 0.0),
    "sponge_green": ((0.10, 0.50, 0.25, 1.0), 0.0, 0.0, 0.0),
    "steel": ((0.72, 0.73, 0.75, 1.0), 0.9, 0.8, 0.0),
    "cardboard": ((0.72, 0.55, 0.35, 1.0), 0.05, 0.1, 0.0),
    "box_print": ((0.20, 0.45, 0.65, 1.0), 0.2, 0.3, 0.0),
    "lemon": ((0.98, 0.90, 0.20, 1.0), 0.4, 0.5, 0.0),
}


def material_dict(name: str) -> dict:
    rgba, specular, shininess, reflectance = MATERIALS[name]
    return {"rgba": list(rgba), "specular": specular, "shininess": shininess, "reflectance": reflectance}
