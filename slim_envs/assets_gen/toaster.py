"""Toaster (static, one slot along +x) and a slice of toast that stands in the slot.

The slot is `slot_length x slot_width` and its floor (the raised carriage, as in a toaster that has
popped up) sits `carriage_depth` below the top, so a 10 cm slice stands with 5 cm above the top. Why 5:
the Jaco's fingertips curl in over a thin slice, so they must start beside it, ~2.5 cm below its top,
and still clear the toaster; in a mocap-hand check (fingers at 1 N m) a slice sticking out 4.5 cm was
lifted from one hand height only, 5 cm from a 5 mm band (pinch site 1-1.5 cm above the toaster top). Visually the slot is a dark opening on the top; the body's collision is five boxes
framing the slot (below, both ends, both sides).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import box, merge, prism, revolve, rot, rounded_box, transform
from .model import CollisionPart, PropAsset, VisualPart, box_part


@dataclass(frozen=True)
class ToasterParams:
    length: float = 0.22           # along x (the slot's long axis)
    width: float = 0.14            # along y
    height: float = 0.16
    slot_length: float = 0.125
    slot_width: float = 0.025
    carriage_depth: float = 0.05   # slot floor below the top (the slice sticks out 10 - 5 cm)
    corner_radius: float = 0.018
    mass: float = 1.6


@dataclass(frozen=True)
class ToastParams:
    width: float = 0.10            # along x
    height: float = 0.10           # along z (standing)
    thickness: float = 0.013       # along y
    shoulder: float = 0.032        # height of the domed top above the straight sides
    bottom_round: float = 0.008
    crust: float = 0.005           # crust border seen on the faces
    mass: float = 0.03


def _cylinder_x(radius, x0, x1, y, z, segments=20):
    """Short closed cylinder along +x from x0 to x1 (a knob)."""
    m = revolve([(0.0, x0), (radius, x0), (radius, x1), (0.0, x1)], segments=segments)
    return transform(m, rot("y", np.pi / 2), (0.0, y, z))    # revolve axis +z -> +x


def _toaster_visual(p: ToasterParams):
    L, W, H = p.length, p.width, p.height
    foot = 0.006
    body = transform(rounded_box((L, W, H - foot), p.corner_radius, 4), translation=(0, 0, foot + (H - foot) / 2))
    # Chrome: a top panel just proud of the flat top, and end plates on both short faces.
    top = transform(rounded_box((L - 2 * p.corner_radius, W - 2 * p.corner_radius, 0.002), 0.0009, 1),
                    translation=(0, 0, H + 0.0005))
    rim = transform(rounded_box((p.slot_length + 0.012, p.slot_width + 0.012, 0.003), 0.0014, 1),
                    translation=(0, 0, H + 0.0016))
    ends = [transform(rounded_box((0.004, W - 2 * p.corner_radius, H - foot - 2 * p.corner_radius), 0.0015, 1),
                      translation=(s * (L / 2 + 0.0005), 0, foot + (H - foot) / 2)) for s in (-1, 1)]
    chrome = merge([top, rim] + ends)
    slot = box((-p.slot_length / 2, -p.slot_width / 2, H + 0.0031), (p.slot_length / 2, p.slot_width / 2, H + 0.0034))
    # Black plastic: feet, the lever in a dark track on the +x end, and a browning knob below it.
    feet = [transform(revolve([(0, 0), (0.008, 0), (0.008, foot + 0.002), (0, foot + 0.002)], 16),
                      translation=(sx * (L / 2 - 0.03), sy * (W / 2 - 0.03), 0)) for sx in (-1, 1) for sy in (-1, 1)]
    lever = transform(rounded_box((0.026, 0.034, 0.012), 0.004, 2), translation=(L / 2 + 0.013, 0, H * 0.6))
    knob = _cylinder_x(0.011, L / 2, L / 2 + 0.012, 0.0, H * 0.28)
    black = merge(feet + [lever, knob])
    track = box((L / 2 + 0.0006, -0.004, H * 0.25 + 0.02), (L / 2 + 0.0016, 0.004, H * 0.85))
    return [VisualPart("", body, "toaster_red", 40.0), VisualPart("chrome", chrome, "chrome", 40.0),
            VisualPart("black", black, "black_plastic", 40.0),
            VisualPart("slot", merge([slot, track]), "slot_dark", 40.0)]


def _toaster_collision(p: ToasterParams):
    L, W, H = p.length, p.width, p.height
    sl, sw, floor = p.slot_length / 2, p.slot_width / 2, H - p.carriage_depth
    return [
        box_part((-L / 2, -W / 2, 0.0), (L / 2, W / 2, floor)),      # below the slot (carriage)
        box_part((-L / 2, -W / 2, floor), (-sl, W / 2, H)),          # -x end
        box_part((sl, -W / 2, floor), (L / 2, W / 2, H)),            # +x end
        box_part((-sl, -W / 2, floor), (sl, -sw, H)),                # -y side of the slot
        box_part((-sl, sw, floor), (sl, W / 2, H)),                  # +y side of the slot
    ]


def _toast_outline(p: ToastParams, n_top: int = 14) -> np.ndarray:
    """Convex (x, z) outline of a slice centred at the origin: rounded bottom, straight sides, domed top."""
    hw, hh = p.width / 2, p.height / 2
    side_top = hh - p.shoulder
    pts = []
    br = p.bottom_round
    for a in np.linspace(-np.pi / 2, 0.0, 4):          # bottom-right corner
        pts.append((hw - br + br * np.cos(a), -hh + br + br * np.sin(a)))
    # Domed top: a superellipse from the right shoulder over to the left one (exponent < 2 -> fuller).
    for a in np.linspace(0.0, np.pi, n_top + 1):
        c, s = np.cos(a), np.sin(a)
        pts.append((hw * np.sign(c) * abs(c) ** 0.7, side_top + p.shoulder * abs(s) ** 0.7))
    for a in np.linspace(np.pi, 1.5 * np.pi, 4):       # bottom-left corner
        pts.append((-hw + br + br * np.cos(a), -hh + br + br * np.sin(a)))
    return np.array(pts)


def _xz_prism(outline, thickness):
    """Outline in (x, z) extruded along y, centred (a convex solid)."""
    m = prism(outline, -thickness / 2, thickness / 2)    # built in (x, y=z_outline, z=y)
    return transform(m, np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]))


def _toast(p: ToastParams) -> PropAsset:
    outline = _toast_outline(p)
    crust = _xz_prism(outline, p.thickness)
    centre = outline.mean(axis=0)
    inset = centre + (outline - centre) * (1 - p.crust / (p.width / 2))
    face = _xz_prism(inset, p.thickness + 0.0006)
    return PropAsset(
        name="toast",
        doc=("Slice of toast standing upright: faces normal to y (thickness along y), width along x, domed "
             "top crust at +z; origin at the centre of the slice's bounding box."),
        mass=p.mass,
        visual=[VisualPart("", crust, "toast_crust", 30.0), VisualPart("face", face, "toast_face", 30.0)],
        collision=[CollisionPart(crust)],     # the crust prism is the slice's convex hull
        sites={"center": (0.0, 0.0, 0.0), "top": (0.0, 0.0, p.height / 2)},
        dims={"width": p.width, "height": p.height, "thickness": p.thickness},
        graspable=True,
    )


def build(p: ToasterParams = ToasterParams(), t: ToastParams = ToastParams()) -> list:
    toaster = PropAsset(
        name="toaster",
        doc=("Toaster, static; origin at the centre of the footprint on the table, +z up, slot along +x, "
             "lever on the +x end. Slot top centre at site 'slot' (z = height), slot floor at 'slot_floor'."),
        mass=p.mass,
        visual=_toaster_visual(p),
        collision=_toaster_collision(p),
        sites={"center": (0.0, 0.0, p.height / 2), "slot": (0.0, 0.0, p.height),
               "slot_floor": (0.0, 0.0, p.height - p.carriage_depth)},
        dims={"length": p.length, "width": p.width, "height": p.height, "slot_length": p.slot_length,
              "slot_width": p.slot_width, "carriage_depth": p.carriage_depth,
              "toast_grasp_z": p.height + 0.012},
        static=True,
    )
    return [toaster, _toast(t)]
