"""Seeded, tileable procedural patterns (float64 RGB in [0, 1], shape (size, size, 3)).

All arithmetic is float64 numpy (no float32 image ops), so the 8-bit result is the same on every CPU;
every pattern is periodic over the tile, so it repeats on a table without seams.
"""
from __future__ import annotations

import numpy as np


def _cubic_matrix(cells: int, size: int) -> np.ndarray:
    """(size, cells) periodic Catmull-Rom interpolation weights."""
    u = np.arange(size) * (cells / size)
    i0 = np.floor(u).astype(int)
    f = u - i0
    w = np.stack([(-f ** 3 + 2 * f ** 2 - f) / 2, (3 * f ** 3 - 5 * f ** 2 + 2) / 2,
                  (-3 * f ** 3 + 4 * f ** 2 + f) / 2, (f ** 3 - f ** 2) / 2], axis=1)
    m = np.zeros((size, cells))
    for k in range(4):
        np.add.at(m, (np.arange(size), (i0 - 1 + k) % cells), w[:, k])
    return m


def noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Smooth periodic value noise in [0, 1]."""
    a = _cubic_matrix(cells, size)
    return np.clip(a @ rng.random((cells, cells)) @ a.T, 0.0, 1.0)


def fbm(rng: np.random.Generator, size: int, cells: int = 4, octaves: int = 5) -> np.ndarray:
    """Fractal noise in [0, 1]: octaves of value noise, each twice as fine and half as strong."""
    total, amp, norm = np.zeros((size, size)), 1.0, 0.0
    for k in range(octaves):
        total += amp * noise(rng, size, min(cells * 2 ** k, size))
        norm += amp
        amp *= 0.5
    total /= norm
    return (total - total.min()) / (np.ptp(total) + 1e-12)


def grid(size: int):
    """Pixel-centre coordinates in [0, 1): (y, x) arrays."""
    c = (np.arange(size) + 0.5) / size
    return np.meshgrid(c, c, indexing="ij")


def mix(a, b, t) -> np.ndarray:
    """Blend colours a -> b by t (scalar field)."""
    t = np.asarray(t)[..., None]
    return np.asarray(a, dtype=np.float64) * (1 - t) + np.asarray(b, dtype=np.float64) * t


def wood(rng, size, light, dark, planks=4, grain=9, vertical=False):
    y, x = grid(size)
    if vertical:
        x, y = y, x
    plank = np.floor(y * planks).astype(int)
    offsets = rng.random(planks)
    tones = rng.uniform(-0.08, 0.08, planks)
    warp = fbm(rng, size, 3, 4)
    phase = grain * (y * planks - plank) + 3 * warp + offsets[plank] * 5 + 0.5 * np.sin(2 * np.pi * x)
    ring = np.sin(2 * np.pi * phase)
    streak = noise(rng, size, 64)
    t = 0.45 + 0.3 * ring ** 3 + 0.25 * (streak - 0.5)
    img = mix(light, dark, np.clip(t, 0, 1)) * (1 + tones[plank])[..., None]
    seam = np.abs((y * planks) - np.round(y * planks)) < 0.012 * planks
    img[seam] *= 0.6
    # Staggered butt joints along each plank.
    joint = np.abs(((x + offsets[plank]) * 2) % 1.0) < 0.006
    img[joint] *= 0.7
    return img


def marble(rng, size, base, vein, turbulence=1.6, lines=3):
    y, x = grid(size)
    t = fbm(rng, size, 3, 6)
    v = np.abs(np.sin(2 * np.pi * (lines * (x + y) + turbulence * t)))
    veins = np.clip(1 - v, 0, 1) ** 6
    cloud = fbm(rng, size, 2, 4)
    return mix(mix(base, np.asarray(base) * 0.92, cloud), vein, veins * 0.85)


def checker(rng, size, a, b, n=8, grain=0.04):
    y, x = grid(size)
    t = ((np.floor(x * n) + np.floor(y * n)) % 2).astype(float)
    img = mix(a, b, t)
    return img * (1 + grain * (noise(rng, size, 32) - 0.5))[..., None]


def fabric(rng, size, warp_c, weft_c, threads=48):
    y, x = grid(size)
    over = ((np.floor(x * threads) + np.floor(y * threads)) % 2).astype(float)
    sx = np.sin(np.pi * ((x * threads) % 1.0)) ** 0.5
    sy = np.sin(np.pi * ((y * threads) % 1.0)) ** 0.5
    shade = np.where(over > 0, sx, sy)
    img = mix(warp_c, weft_c, over) * (0.65 + 0.35 * shade)[..., None]
    return img * (1 + 0.08 * (fbm(rng, size, 8, 3) - 0.5))[..., None]


def tiles(rng, size, colours, grout, n=4, grout_w=0.03, jitter=0.06, stagger=False):
    y, x = grid(size)
    row = np.floor(y * n).astype(int)
    if stagger:
        x = (x + 0.5 * (row % 2) / n) % 1.0
    col = np.floor(x * n).astype(int)
    pick = rng.integers(0, len(colours), size=(n, n))
    tone = rng.uniform(-jitter, jitter, size=(n, n))
    img = np.asarray(colours, dtype=np.float64)[pick[row, col]] * (1 + tone[row, col])[..., None]
    img = img * (1 + 0.08 * (fbm(rng, size, 8, 3) - 0.5))[..., None]
    fx, fy = (x * n) % 1.0, (y * n) % 1.0
    line = (np.minimum(fx, 1 - fx) < grout_w * n / 2) | (np.minimum(fy, 1 - fy) < grout_w * n / 2)
    img[line] = grout
    return img


def concrete(rng, size, base, speckle=0.12):
    t = fbm(rng, size, 4, 6)
    img = mix(np.asarray(base) * 0.85, np.asarray(base) * 1.1, t)
    dots = rng.random((size, size)) < 0.015
    img[dots] *= 1 - speckle * 2
    return img


def chips(rng, size, base, chip_colours, count=260, r=(1.5, 5.0)):
    """Terrazzo / granite: a base with scattered flat chips (wrapped at the tile edges)."""
    img = np.ones((size, size, 3)) * np.asarray(base, dtype=np.float64)
    img *= (1 + 0.06 * (fbm(rng, size, 4, 4) - 0.5))[..., None]
    reach = int(np.ceil(r[1] * 1.3)) + 1
    offsets = np.arange(-reach, reach + 1)
    for _ in range(count):
        cy, cx = rng.uniform(0, size, 2)
        rad = rng.uniform(*r)
        colour = np.asarray(chip_colours[rng.integers(len(chip_colours))], dtype=np.float64)
        stretch = rng.uniform(0.6, 1.6)
        rows, cols = (int(cy) + offsets) % size, (int(cx) + offsets) % size     # a window, wrapped
        dy = (int(cy) + offsets)[:, None] - cy
        dx = (int(cx) + offsets)[None, :] - cx
        inside = dy ** 2 + dx ** 2 * stretch < rad ** 2
        window = img[np.ix_(rows, cols)]
        window[inside] = colour
        img[np.ix_(rows, cols)] = window
    return img


def brick(rng, size, brick_c, mortar, rows=8, per_row=4):
    y, x = grid(size)
    row = np.floor(y * rows).astype(int)
    xs = (x + 0.5 * (row % 2) / per_row) % 1.0
    col = np.floor(xs * per_row).astype(int)
    tone = rng.uniform(-0.12, 0.12, size=(rows, per_row))
    img = np.asarray(brick_c, dtype=np.float64) * (1 + tone[row, col])[..., None]
    img = img * (1 + 0.2 * (fbm(rng, size, 16, 3) - 0.5))[..., None]
    fy, fx = (y * rows) % 1.0, (xs * per_row) % 1.0
    line = (np.minimum(fy, 1 - fy) < 0.06) | (np.minimum(fx, 1 - fx) < 0.03)
    img[line] = mortar
    return img


def stripes(rng, size, a, b, n=8, line=None):
    y, x = grid(size)
    t = ((np.floor(x * n)) % 2).astype(float)
    img = mix(a, b, t)
    if line is not None:
        f = (x * n) % 1.0
        img[np.abs(f - 0.5) < 0.04] = line
    return img * (1 + 0.04 * (noise(rng, size, 16) - 0.5))[..., None]


def dots(rng, size, base, dot, n=6, radius=0.18):
    y, x = grid(size)
    fy, fx = (y * n) % 1.0 - 0.5, ((x * n) + 0.5 * (np.floor(y * n) % 2)) % 1.0 - 0.5
    img = np.ones((size, size, 3)) * np.asarray(base, dtype=np.float64)
    img[fy ** 2 + fx ** 2 < radius ** 2] = dot
    return img * (1 + 0.04 * (noise(rng, size, 16) - 0.5))[..., None]


def hexagons(rng, size, colours, grout, n=4):
    """Hex tiles; n rows of hexagons per tile (periodic)."""
    y, x = grid(size)
    py = y * n * np.sqrt(3)                    # hexagon lattice: rows sqrt(3) apart in these units
    px = x * n * 3 / 2 * 2
    best, second, ids = np.full(y.shape, np.inf), np.full(y.shape, np.inf), np.zeros(y.shape, dtype=int)
    cols, rws = int(n * 2), int(n)
    for i in range(-1, cols + 2):
        for j in range(-1, rws + 2):
            cx, cy = i * 1.5, j * np.sqrt(3) + (np.sqrt(3) / 2 if i % 2 else 0)
            d = np.sqrt((px - cx) ** 2 + (py - cy) ** 2)
            closer = d < best
            second = np.where(closer, best, np.minimum(second, d))
            best = np.where(closer, d, best)
            ids = np.where(closer, (i % cols) * rws + (j % rws), ids)
    pick = rng.integers(0, len(colours), size=cols * rws)
    tone = rng.uniform(-0.05, 0.05, size=cols * rws)
    img = np.asarray(colours, dtype=np.float64)[pick[ids]] * (1 + tone[ids])[..., None]
    edge = second - best < 0.09        # near the Voronoi boundary between two hexagons
    img[edge] = grout
    return img


def speckled(rng, size, base, amount=0.08, cells=32):
    return np.asarray(base, dtype=np.float64) * (1 + amount * (fbm(rng, size, cells // 4, 4) - 0.5))[..., None] \
        * np.ones((size, size, 1))
