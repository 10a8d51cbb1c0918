"""Small surface builders shared by the prop families (revolve, sweep, rounded box, prisms).

All builders return `trimesh.Trimesh(process=False)` so vertex and face order is exactly what the code
wrote (deterministic output), with faces wound outward for closed surfaces.
"""
from __future__ import annotations

import numpy as np
import trimesh

from .meshio import hull, orient_outward, snap

AXIS_EPS = 1e-9


def _mesh(vertices, faces, closed: bool = True) -> trimesh.Trimesh:
    vertices = snap(vertices)
    faces = np.asarray(faces, dtype=np.int64)
    if closed:
        faces = orient_outward(vertices, faces)
    return trimesh.Trimesh(vertices, faces, process=False)


def _ring_faces(a0: int, b0: int, n: int) -> list:
    """Quads between ring a (n vertices from a0) and ring b, as two triangles each."""
    out = []
    for i in range(n):
        j = (i + 1) % n
        out += [(a0 + i, a0 + j, b0 + j), (a0 + i, b0 + j, b0 + i)]
    return out


def _fan_faces(pole: int, ring0: int, n: int, pole_first: bool) -> list:
    out = []
    for i in range(n):
        j = (i + 1) % n
        # Same winding as _ring_faces with one ring collapsed to the pole.
        out.append((pole, ring0 + j, ring0 + i) if pole_first else (pole, ring0 + i, ring0 + j))
    return out


def revolve(profile, segments: int = 32, radial=None) -> trimesh.Trimesh:
    """Surface of revolution about +z of a (r, z) polyline. Points with r == 0 become poles.

    radial(theta (n,), z) -> (n,) optional multiplicative radius factor, for organic bumps.
    A profile that starts and ends on the axis gives a closed (watertight) surface.
    """
    profile = np.asarray(profile, dtype=np.float64)
    theta = np.arange(segments) * (2.0 * np.pi / segments)
    vertices, rings = [], []          # rings[k] = (start index, is_pole)
    for r, z in profile:
        start = len(vertices)
        if r <= AXIS_EPS:
            vertices.append((0.0, 0.0, z))
            rings.append((start, True))
            continue
        scale = radial(theta, z) if radial is not None else np.ones(segments)
        rr = r * scale
        vertices.extend(np.column_stack([rr * np.cos(theta), rr * np.sin(theta), np.full(segments, z)]))
        rings.append((start, False))
    faces = []
    for (a, a_pole), (b, b_pole) in zip(rings[:-1], rings[1:]):
        if a_pole and b_pole:
            continue
        if a_pole:
            faces += _fan_faces(a, b, segments, pole_first=True)
        elif b_pole:
            faces += _fan_faces(b, a, segments, pole_first=False)
        else:
            faces += _ring_faces(a, b, segments)
    closed = rings[0][1] and rings[-1][1]
    return _mesh(np.array(vertices), faces, closed=closed)


def _frames(path: np.ndarray):
    """Parallel-transport frames (tangent, normal, binormal) along a 3D polyline."""
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    helper = np.array([0.0, 0.0, 1.0]) if abs(tangent[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    normal = np.cross(tangent[0], helper)
    normal /= np.linalg.norm(normal)
    normals = []
    for t in tangent:
        normal = normal - np.dot(normal, t) * t
        normal /= np.linalg.norm(normal)
        normals.append(normal)
    normals = np.array(normals)
    return tangent, normals, np.cross(tangent, normals)


def sweep(path, radii, segments: int = 12, squash=(1.0, 1.0), section=None) -> trimesh.Trimesh:
    """Closed tube along a polyline with per-point radius (ends capped by poles).

    squash scales the cross-section along the frame's (normal, binormal): (1, 0.3) gives a flat blade.
    section: optional (segments,) radius factors around the cross-section (ridges).
    """
    path = np.asarray(path, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    tangent, normal, binormal = _frames(path)
    theta = np.arange(segments) * (2.0 * np.pi / segments)
    factor = np.ones(segments) if section is None else np.asarray(section, dtype=np.float64)
    c, s = np.cos(theta) * squash[0] * factor, np.sin(theta) * squash[1] * factor
    vertices = [path[0] - tangent[0] * radii[0] * 0.5]
    for p, n, b, r in zip(path, normal, binormal, radii):
        vertices.extend(p + r * (np.outer(c, n) + np.outer(s, b)))
    vertices.append(path[-1] + tangent[-1] * radii[-1] * 0.5)
    vertices = np.array(vertices)
    faces = _fan_faces(0, 1, segments, pole_first=True)
    for k in range(len(path) - 1):
        faces += _ring_faces(1 + k * segments, 1 + (k + 1) * segments, segments)
    faces += _fan_faces(len(vertices) - 1, 1 + (len(path) - 1) * segments, segments, pole_first=False)
    return _mesh(vertices, faces)


def sphere_points(center, radii, n_lat: int = 8, n_lon: int = 16) -> np.ndarray:
    """Points on an ellipsoid surface (lat-long grid plus poles), for hulls."""
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 1)[1:-1]
    lon = np.arange(n_lon) * (2 * np.pi / n_lon)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    pts = np.column_stack([np.cos(la).ravel() * np.cos(lo).ravel(),
                           np.cos(la).ravel() * np.sin(lo).ravel(),
                           np.sin(la).ravel()])
    pts = np.vstack([pts, [[0, 0, -1.0], [0, 0, 1.0]]])
    return np.asarray(center) + pts * np.asarray(radii)


def rounded_box(size, radius: float, corner_segments: int = 3) -> trimesh.Trimesh:
    """Box of full extents `size` centred at the origin with edges rounded by `radius` (convex)."""
    half = np.asarray(size, dtype=np.float64) / 2.0 - radius
    n = corner_segments
    lat = np.linspace(0, np.pi / 2, n + 1)
    lon = np.linspace(0, np.pi / 2, n + 1)
    octant = np.array([(np.cos(a) * np.cos(b), np.cos(a) * np.sin(b), np.sin(a)) for a in lat for b in lon])
    points = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            for sz in (-1, 1):
                sign = np.array([sx, sy, sz], dtype=np.float64)
                points.append(sign * (half + radius * octant))
    return hull(np.vstack(points))


def box_points(lo, hi) -> np.ndarray:
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def box(lo, hi) -> trimesh.Trimesh:
    """Axis-aligned box from corner lo to corner hi (a convex part)."""
    return hull(box_points(lo, hi))


def ring_segments(tiers, segments: int, phase: float = 0.0) -> list:
    """Convex wall pieces of a solid of revolution.

    tiers: list of ((r, z) inner-low, outer-low, inner-high, outer-high): the wall's cross-section
    quadrilateral for one height band. Each piece is the hull of that quadrilateral swept over one
    angular step; its outer edges get a mid-angle point so the outside stays round.
    Returns the pieces tier-major within each angular step.
    """
    parts = []
    step = 2 * np.pi / segments
    for k in range(segments):
        a0, a1 = phase + k * step, phase + (k + 1) * step
        am = 0.5 * (a0 + a1)
        for in0, out0, in1, out1 in tiers:
            pts = []
            for a in (a0, a1):
                c, s = np.cos(a), np.sin(a)
                pts += [(r * c, r * s, z) for r, z in (in0, out0, in1, out1)]
            c, s = np.cos(am), np.sin(am)
            pts += [(r * c, r * s, z) for r, z in (out0, out1)]
            parts.append(hull(np.array(pts)))
    return parts


def prism(polygon2d, z0: float, z1: float) -> trimesh.Trimesh:
    """Convex hull of a 2D polygon (in x, y) extruded from z0 to z1."""
    poly = np.asarray(polygon2d, dtype=np.float64)
    lo = np.column_stack([poly, np.full(len(poly), z0)])
    hi = np.column_stack([poly, np.full(len(poly), z1)])
    return hull(np.vstack([lo, hi]))


def disc_polygon(radius: float, segments: int, phase: float = 0.0) -> np.ndarray:
    a = phase + np.arange(segments) * (2 * np.pi / segments)
    return np.column_stack([radius * np.cos(a), radius * np.sin(a)])


def transform(mesh: trimesh.Trimesh, rotation=None, translation=None) -> trimesh.Trimesh:
    """Rotate (3x3) then translate a mesh; keeps vertex/face order."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if rotation is not None:
        v = v @ np.asarray(rotation).T
    if translation is not None:
        v = v + np.asarray(translation)
    faces = np.asarray(mesh.faces)
    if rotation is not None and np.linalg.det(rotation) < 0:
        faces = faces[:, ::-1]
    return trimesh.Trimesh(snap(v), faces, process=False)


def rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def merge(meshes) -> trimesh.Trimesh:
    """Concatenate meshes into one visual mesh (order preserved)."""
    vertices, faces, offset = [], [], 0
    for m in meshes:
        vertices.append(np.asarray(m.vertices))
        faces.append(np.asarray(m.faces) + offset)
        offset += len(m.vertices)
    return trimesh.Trimesh(np.vstack(vertices), np.vstack(faces), process=False)
