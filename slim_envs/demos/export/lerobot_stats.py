"""Feature statistics in LeRobot's layout: per episode (``meta/episodes`` columns ``stats/<key>/<stat>``)
and over the whole dataset (``meta/stats.json``).

Stats per feature: min, max, mean, std (population), count and the quantiles q01, q10, q50, q90, q99.
Shapes follow LeRobot: a (1,)-shaped feature gives (1,) arrays, a (D,) vector (D,), a video per channel
(3, 1, 1) with values scaled to [0, 1] and ``count`` the number of frames. All are exact: vectors use
numpy's linear-interpolation quantiles over every step, videos a 256-bin histogram of every pixel (the
quantile is the smallest value whose cumulative share reaches q), and the dataset stats are computed
from all the data, not pooled from the episodes' approximations.
"""
from __future__ import annotations

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
STAT_KEYS = ("min", "max", "mean", "std", "count") + QUANTILE_KEYS


def vector_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """(T,) or (T, D) values -> stats of shape (1,) or (D,)."""
    x = np.asarray(values, np.float64)
    if x.ndim == 1:
        x = x[:, None]
    q = np.quantile(x, QUANTILES, axis=0)
    out = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0),
           "count": np.array([len(x)], np.int64)}
    out.update({k: q[i] for i, k in enumerate(QUANTILE_KEYS)})
    return out


def channel_histogram(frames: np.ndarray) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (3, 256) pixel counts per channel."""
    flat = np.asarray(frames, np.uint8).reshape(-1, 3)
    return np.stack([np.bincount(flat[:, c], minlength=256) for c in range(3)]).astype(np.int64)


def image_stats(hist: np.ndarray, frames: int) -> dict[str, np.ndarray]:
    """Stats of (3, 256) channel histograms, values scaled to [0, 1], each (3, 1, 1); count = frames."""
    levels = np.arange(256, dtype=np.float64)
    n = hist.sum(1).astype(np.float64)
    mean = (hist * levels).sum(1) / n
    var = (hist * (levels - mean[:, None]) ** 2).sum(1) / n
    present = hist > 0
    lo = present.argmax(1).astype(np.float64)
    hi = 255.0 - present[:, ::-1].argmax(1)
    cdf = np.cumsum(hist, 1) / n[:, None]
    out = {"min": lo, "max": hi, "mean": mean, "std": np.sqrt(var)}
    for k, q in zip(QUANTILE_KEYS, QUANTILES):
        out[k] = np.array([float(np.searchsorted(cdf[c], q - 1e-12)) for c in range(3)])
    scaled = {k: (v / 255.0).reshape(3, 1, 1) for k, v in out.items()}
    scaled["count"] = np.array([frames], np.int64)
    return {k: scaled[k] for k in STAT_KEYS}


def as_json(stats: dict[str, dict[str, np.ndarray]]) -> dict:
    return {key: {k: np.asarray(v).tolist() for k, v in s.items()} for key, s in stats.items()}


def flat_columns(stats: dict[str, dict[str, np.ndarray]]) -> dict[str, list]:
    """``stats/<feature>/<stat>`` -> nested list, as the episodes table stores them."""
    return {f"stats/{key}/{k}": np.asarray(v).tolist() for key, s in stats.items() for k, v in s.items()}
