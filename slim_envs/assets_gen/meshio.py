"""Deterministic mesh plumbing: grid snapping, crease-aware vertex normals and a fixed-format OBJ writer.

Every coordinate is snapped to a GRID (10 micrometres) before any hull or normal is computed, so the
qhull input and the written text are identical on every run; the writer prints exactly the snapped
values, so reading a file back gives the same points the hull was built from (convexity survives).
"""
from __future__ import annotations

import io

import numpy as np
import trimesh

GRID = 1e-5            # metres; OBJ coordinates are written with 5 decimals
NORMAL_DECIMALS = 4    # vertex normals are written with 4 decimals


def snap(points: np.ndarray) -> np.ndarray:
    """Round coordinates to the 10 um grid (and turn -0.0 into 0.0)."""
    out = np.round(np.asarray(points, dtype=np.float64) / GRID) * GRID
    out[out == 0.0] = 0.0
    return out


def hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of snapped points: the one way collision parts are made."""
    mesh = trimesh.convex.convex_hull(snap(points))
    if not (mesh.is_convex and mesh.is_watertight):
        raise ValueError("hull is not a closed convex mesh")
    return mesh


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    tri = vertices[faces]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def orient_outward(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flip the winding of a closed surface whose normals point inward."""
    if signed_volume(vertices, faces) < 0:
        return faces[:, ::-1].copy()
    return faces


def crease_normals(vertices: np.ndarray, faces: np.ndarray, crease_deg: float = 35.0):
    """Split vertices along sharp edges and give every corner an area-weighted smooth normal.

    A corner averages the normals of the faces around its vertex that lie within `crease_deg` of its own
    face, so revolved walls look round while rims, lips and box edges stay crisp.
    Returns (vertices, normals, faces) ready for `write_obj`.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    keep = area2 > 1e-14                      # drop degenerate slivers (poles, snapped duplicates)
    faces, cross, area2 = faces[keep], cross[keep], area2[keep]
    face_n = cross / area2[:, None]

    corner_v = faces.reshape(-1)
    corner_f = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(corner_v, kind="stable")
    counts = np.bincount(corner_v, minlength=len(vertices))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(order)) - starts[corner_v[order]]
    table = np.full((len(vertices), max(int(counts.max()), 1)), -1, dtype=np.int64)
    table[corner_v[order], rank] = corner_f[order]

    neighbours = table[corner_v]                                   # (3F, maxdeg) faces around each corner
    valid = neighbours >= 0
    nb = np.where(valid, neighbours, 0)
    dots = np.einsum("ckj,cj->ck", face_n[nb], face_n[corner_f])
    weight = np.where(valid & (dots >= np.cos(np.radians(crease_deg))), area2[nb], 0.0)
    normal = np.einsum("ck,ckj->cj", weight, face_n[nb])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.round(normal, NORMAL_DECIMALS)
    normal[normal == 0.0] = 0.0

    key = np.column_stack([corner_v.astype(np.float64), normal])
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    return vertices[uniq[:, 0].astype(np.int64)], uniq[:, 1:], inverse.reshape(-1, 3)


def obj_text(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None) -> str:
    """Wavefront OBJ text with fixed float formatting (5 decimals for positions, 4 for normals)."""
    vertices = snap(vertices)
    buf = io.StringIO()
    buf.write("# slim-bench generated mesh\n")
    for x, y, z in vertices:
        buf.write(f"v {x:.5f} {y:.5f} {z:.5f}\n")
    if normals is not None:
        for x, y, z in normals:
            buf.write(f"vn {x:.4f} {y:.4f} {z:.4f}\n")
        for a, b, c in np.asarray(faces) + 1:
            buf.write(f"f {a}//{a} {b}//{b} {c}//{c}\n")
    else:
        for a, b, c in np.asarray(faces) + 1:
            buf.write(f"f {a} {b} {c}\n")
    return buf.getvalue()


def visual_obj(mesh: trimesh.Trimesh, crease_deg: float = 35.0) -> str:
    v, n, f = crease_normals(snap(mesh.vertices), mesh.faces, crease_deg)
    return obj_text(v, f, n)


def collision_obj(mesh: trimesh.Trimesh) -> str:
    return obj_text(mesh.vertices, mesh.faces)
