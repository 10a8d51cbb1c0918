"""Task-irrelevant household objects for the `distractor` condition.

Frame convention for every distractor: origin at the centre of its footprint on the table (z = 0 is the
resting contact plane), +z up, longest horizontal extent along x.
"""
from __future__ import annotations

import numpy as np

from .geometry import (disc_polygon, merge, prism, revolve, ring_segments, rounded_box, sphere_points,
                       sweep, transform)
from .meshio import hull
from .model import CollisionPart, PropAsset, VisualPart, box_part


def _asset(name, what, mass, visual, collision, dims=None, centre_z=None):
    lo = np.vstack([p.mesh.vertices for p in collision]).min(axis=0)
    hi = np.vstack([p.mesh.vertices for p in collision]).max(axis=0)
    z = (lo[2] + hi[2]) / 2 if centre_z is None else centre_z
    return PropAsset(
        name=name, doc=f"{what}. Origin at the footprint centre on the table, +z up, long side along x.",
        mass=mass, visual=visual, collision=collision, sites={"center": (0.0, 0.0, float(z))},
        dims=dict(dims or {}, height=float(hi[2])))


def mug() -> PropAsset:
    r, h, wall, bottom = 0.04, 0.095, 0.004, 0.006
    profile = [(0, 0), (r - 0.003, 0), (r, 0.003), (r, h - 0.002), (r - wall / 2, h), (r - wall, h - 0.002),
               (r - wall, bottom + 0.003), (r - wall - 0.003, bottom), (0, bottom)]
    body = revolve(profile, segments=40)
    a = np.linspace(np.pi / 2, -np.pi / 2, 13)
    centre = np.array([r - 0.004, 0.0, h * 0.52])
    path = centre + np.column_stack([0.032 * np.cos(a), np.zeros_like(a), 0.030 * np.sin(a)])
    handle = sweep(path, np.full(len(path), 0.0055), segments=12, squash=(1.0, 0.75))
    # Collision: bottom + 12 wall pieces (hollow, like the real mug) + the handle in three hulls.
    tier = ((r - wall, 0.0005), (r, 0.0005), (r - wall, h), (r, h))
    collision = [CollisionPart(prism(disc_polygon(r, 12), 0.0, bottom))]
    collision += [CollisionPart(m) for m in ring_segments([tier], 12)]
    for k in range(3):
        seg = path[4 * k:4 * k + 5]
        pts = np.vstack([sphere_points(p, (0.0055, 0.0055, 0.0055), 3, 6) for p in seg])
        collision.append(CollisionPart(hull(pts)))
    return _asset("mug", "Ceramic mug, handle on +x", 0.3,
                  [VisualPart("", merge([body, handle]), "mug_yellow", 40.0)], collision,
                  dims={"radius": r}, centre_z=h / 2)


def soda_can() -> PropAsset:
    r, h = 0.033, 0.122
    profile = [(0, 0.004), (0.024, 0.0), (0.029, 0.0), (0.031, 0.004), (r, 0.012), (r, h - 0.013),
               (0.028, h - 0.003), (0.028, h), (0.026, h), (0.025, h - 0.002), (0, h - 0.002)]
    can = revolve(profile, segments=40)
    label = revolve([(0, 0.014), (r + 0.0003, 0.014), (r + 0.0003, h - 0.015), (0, h - 0.015)], segments=40)
    return _asset("soda_can", "Soda can standing upright", 0.35,
                  [VisualPart("", label, "can_red", 40.0), VisualPart("metal", can, "can_silver", 40.0)],
                  [CollisionPart(hull(revolve(profile, segments=16).vertices))], dims={"radius": r})


def banana() -> PropAsset:
    bend, span = 0.11, np.radians(95)
    a = np.linspace(-span / 2, span / 2, 17)
    path = np.column_stack([bend * np.sin(a), bend * (np.cos(a) - np.cos(span / 2)) - 0.03, np.zeros_like(a)])
    t = np.linspace(0, 1, len(a))
    radii = 0.0045 + 0.0135 * np.sin(np.pi * t) ** 0.6
    path[:, 2] = radii.max()                            # lying on its side, belly on the table
    section = np.where(np.arange(10) % 2 == 0, 1.0, 0.92)   # soft ridges of a banana
    skin = sweep(path, radii, segments=10, section=section)
    head = (path[-1] - path[-2]) / np.linalg.norm(path[-1] - path[-2])
    tail = (path[0] - path[1]) / np.linalg.norm(path[0] - path[1])
    tip = sweep([path[-1], path[-1] + 0.006 * head], [0.0042, 0.0035], segments=8)     # dark blossom end
    stem = sweep([path[0], path[0] + 0.014 * tail], [0.0042, 0.0032], segments=8)      # stalk
    collision = []
    for k in range(4):
        seg = slice(4 * k, 4 * k + 5)
        pts = np.vstack([sphere_points(p, (rr, rr, rr), 3, 8) for p, rr in zip(path[seg], radii[seg])])
        collision.append(CollisionPart(hull(pts)))
    return _asset("banana", "Banana lying on its side, curving in the table plane", 0.12,
                  [VisualPart("", skin, "banana", 50.0), VisualPart("tips", merge([tip, stem]), "banana_tip", 50.0)],
                  collision)


def apple() -> PropAsset:
    R, H = 0.038, 0.072
    th = np.linspace(0, np.pi, 25)
    z = H / 2 * (1 - np.cos(th))
    r = R * np.sin(th) * (1 + 0.08 * (z / H - 0.5))
    dimple = 0.008 * np.exp(-(np.sin(th) / 0.3) ** 2)
    z = z + np.where(th < np.pi / 2, dimple * 0.6, -dimple)
    z = z - z.min()
    profile = np.column_stack([r, z])
    profile[0, 0] = profile[-1, 0] = 0.0
    body = revolve(profile, segments=32, radial=lambda th_, zz: 1 + 0.015 * np.cos(5 * th_))
    stem_path = np.array([[0, 0, z[-1] - 0.002], [0.001, 0, z[-1] + 0.008], [0.004, 0, z[-1] + 0.015]])
    stem = sweep(stem_path, [0.0018, 0.0015, 0.0012], segments=8)
    collision = [CollisionPart(hull(revolve(profile[::2], segments=16).vertices))]
    return _asset("apple", "Red apple standing on its base", 0.15,
                  [VisualPart("", body, "apple_red", 50.0), VisualPart("stem", stem, "stem_brown", 50.0)], collision,
                  dims={"radius": R})


def rubber_duck() -> PropAsset:
    body_pts = np.vstack([sphere_points((0, 0, 0.024), (0.043, 0.031, 0.024), 8, 20),
                          sphere_points((-0.034, 0, 0.036), (0.012, 0.012, 0.010), 4, 10)])
    body_pts[:, 2] = np.maximum(body_pts[:, 2], 0.0)     # flat bottom so it sits upright
    body = hull(body_pts)
    head = hull(sphere_points((0.024, 0, 0.062), (0.021, 0.02, 0.02), 8, 20))
    beak = hull(sphere_points((0.047, 0, 0.058), (0.013, 0.011, 0.0045), 4, 12))
    eyes = merge([hull(sphere_points((0.039, s * 0.011, 0.069), (0.003, 0.003, 0.003), 4, 8)) for s in (-1, 1)])
    return _asset("rubber_duck", "Yellow rubber duck facing +x", 0.04,
                  [VisualPart("", merge([body, head]), "duck_yellow", 60.0),
                   VisualPart("beak", beak, "duck_orange", 60.0), VisualPart("eyes", eyes, "black_plastic", 60.0)],
                  [CollisionPart(body), CollisionPart(head), CollisionPart(beak)])


def sponge() -> PropAsset:
    L, W, foam, scrub = 0.09, 0.06, 0.022, 0.008
    body = transform(rounded_box((L, W, foam), 0.004, 2), translation=(0, 0, foam / 2))
    pad = transform(rounded_box((L, W, scrub + 0.001), 0.002, 1), translation=(0, 0, foam + scrub / 2 - 0.0005))
    return _asset("sponge", "Kitchen sponge, green scrub side up", 0.02,
                  [VisualPart("", body, "sponge_yellow", 30.0), VisualPart("scrub", pad, "sponge_green", 30.0)],
                  [box_part((-L / 2, -W / 2, 0), (L / 2, W / 2, foam + scrub))])


def spoon() -> PropAsset:
    bowl_len, bowl_w, depth, x_bowl = 0.045, 0.03, 0.009, 0.05
    dish = revolve([(0, 0), (0.6, 0.25 * depth), (0.9, 0.6 * depth), (1.0, depth), (0.92, depth),
                    (0.82, 0.75 * depth), (0.5, 0.45 * depth), (0, 0.3 * depth)], segments=28)
    dish = transform(dish, np.diag([bowl_len / 2, bowl_w / 2, 1.0]), (x_bowl, 0, 0))
    t = np.linspace(0, 1, 12)
    path = np.column_stack([x_bowl - bowl_len / 2 + 0.004 - 0.125 * t, np.zeros_like(t), depth - 0.0065 * t])
    width = 0.0035 + 0.0035 * np.abs(np.sin(np.pi * (0.15 + 0.85 * t))) ** 2 * (0.4 + 0.6 * t)
    handle = sweep(path, width, segments=10, squash=(0.35, 1.0))
    shift = np.array([(x_bowl + bowl_len / 2 + path[-1, 0]) / 2, 0, 0])
    dish, handle = transform(dish, translation=-shift), transform(handle, translation=-shift)
    collision = [CollisionPart(hull(dish.vertices))]
    # The handle in two overlapping hulls (it bends down towards its end).
    verts = np.asarray(handle.vertices)
    mid = float(np.median(verts[:, 0]))
    for keep in (verts[:, 0] <= mid + 0.005, verts[:, 0] >= mid - 0.005):
        collision.append(CollisionPart(hull(verts[keep])))
    return _asset("spoon", "Steel table spoon lying bowl-up, bowl at +x", 0.03,
                  [VisualPart("", merge([dish, handle]), "steel", 50.0)], collision)


def tea_box() -> PropAsset:
    L, W, H = 0.12, 0.07, 0.06
    shell = transform(rounded_box((L, W, H), 0.0015, 1), translation=(0, 0, H / 2))
    band = transform(rounded_box((L * 0.55, W + 0.0008, H + 0.0008), 0.0015, 1), translation=(0, 0, H / 2))
    return _asset("tea_box", "Cardboard tea box lying flat", 0.1,
                  [VisualPart("", shell, "cardboard", 30.0), VisualPart("print", band, "box_print", 30.0)],
                  [box_part((-L / 2, -W / 2, 0), (L / 2, W / 2, H))])


def lemon() -> PropAsset:
    R, body_half, half = 0.027, 0.035, 0.043
    x = np.concatenate([np.linspace(-half, -body_half, 4), np.linspace(-body_half, body_half, 21)[1:-1],
                        np.linspace(body_half, half, 4)])
    body = R * np.sqrt(np.clip(1 - (x / body_half) ** 2, 0, None))
    nub = 0.0065 * np.sqrt(np.clip(1 - ((np.abs(x) - 0.031) / 0.012) ** 2, 0, None))   # pointed ends
    r = np.maximum(body, nub)
    profile = np.column_stack([r, x])
    profile[0, 0] = profile[-1, 0] = 0.0
    peel = revolve(profile, segments=28, radial=lambda th, z: 1 + 0.01 * np.cos(7 * th))
    axis_x = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])    # revolve axis +z -> +x
    peel = transform(peel, axis_x, (0, 0, R))
    coarse = transform(revolve(profile[::2], segments=12), axis_x, (0, 0, R))
    return _asset("lemon", "Lemon lying on its side, long axis along x", 0.1,
                  [VisualPart("", peel, "lemon", 50.0)], [CollisionPart(hull(coarse.vertices))],
                  dims={"radius": R})


def build() -> list:
    return [mug(), soda_can(), banana(), apple(), rubber_duck(), sponge(), spoon(), tea_box(), lemon()]

