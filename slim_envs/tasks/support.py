"""Static stability of stacked boxes: the support polygon of one box on another and whether a centre of mass
lies over it.

A rigid body resting on a flat support is statically stable when its centre of mass (with everything it
carries) projects strictly inside the support polygon: the convex region where its bottom face and the
support's top face overlap. Past that edge gravity tips it over the edge. The boxes here stand on a face
(within a few degrees), so their faces are taken in the horizontal plane: a face is the square spanned by the
body's two most horizontal axes, projected onto xy.

Plain arithmetic on a handful of points (no BLAS): the same bits on every CPU.
"""
from __future__ import annotations

import numpy as np


def horizontal_face(center, rot, half: float) -> list[tuple[float, float]]:
    """Corners (counter-clockwise, xy) of a cube's horizontal face: the square of half-side ``half`` spanned by
    the two body axes of ``rot`` (3x3, columns = body axes in the world) closest to horizontal."""
    r = np.asarray(rot, float).reshape(3, 3)
    up = int(np.argmax(np.abs(r[2])))             # the body axis closest to world z
    a, b = [r[:2, k] * half for k in range(3) if k != up]
    cx, cy = float(center[0]), float(center[1])
    corners = [(cx + sa * a[0] + sb * b[0], cy + sa * a[1] + sb * b[1]) for sa, sb in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    return corners if _area(corners) > 0 else corners[::-1]


def _area(poly) -> float:
    return 0.5 * sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(poly, poly[1:] + poly[:1]))


def _side(p, a, b) -> float:
    """> 0 when p is left of the directed edge a -> b (inside a counter-clockwise polygon)."""
    return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])


def intersect(subject, clip) -> list[tuple[float, float]]:
    """The overlap of two convex counter-clockwise polygons (Sutherland-Hodgman); [] when they do not overlap."""
    out = list(subject)
    for a, b in zip(clip, clip[1:] + clip[:1]):
        if not out:
            break
        inp, out = out, []
        for p, q in zip(inp, inp[1:] + inp[:1]):
            sp, sq = _side(p, a, b), _side(q, a, b)
            if sp >= 0:
                out.append(p)
            if (sp >= 0) != (sq >= 0):
                t = sp / (sp - sq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    return out if len(out) >= 3 and _area(out) > 0 else []


def inside_margin(point, poly) -> float:
    """Distance from ``point`` (xy) to the nearest edge of the convex counter-clockwise ``poly``: > 0 inside,
    <= 0 on or outside (-inf for an empty polygon)."""
    if not poly:
        return -np.inf
    best = np.inf
    for a, b in zip(poly, poly[1:] + poly[:1]):
        length = ((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5
        if length > 0:
            best = min(best, _side(point, a, b) / length)
    return float(best)
