"""Per-dataset normalisation to [-1, 1] with the 1st/99th percentiles (the paper's action normalisation).

normalise(x)   = 2 (x - low) / span - 1
unnormalise(y) = (y + 1) span / 2 + low,        span = max(high - low, MIN_SPAN)
The two use the same span, so they are exact inverses (up to float rounding). Neither clips: a value
outside the percentile range maps outside [-1, 1] and back unchanged; the policy adapter clips the final
action to the environment's range, once.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

LOW_PERCENTILE = 1.0
HIGH_PERCENTILE = 99.0
MIN_SPAN = 1e-6     # a constant dimension gets this span instead of dividing by zero


@dataclass(frozen=True)
class Normalizer:
    low: np.ndarray       # (D,) float64
    high: np.ndarray      # (D,) float64

    def __post_init__(self) -> None:
        if self.low.shape != self.high.shape or self.low.ndim != 1:
            raise ValueError(f"low/high must be matching 1-D arrays, got {self.low.shape} and {self.high.shape}")
        if np.any(self.high < self.low):
            raise ValueError("normaliser has high < low")

    @classmethod
    def fit(cls, data: np.ndarray) -> "Normalizer":
        """Percentile range of every column of data (N, D)."""
        data = np.asarray(data, dtype=np.float64).reshape(-1, np.shape(data)[-1])
        low, high = np.percentile(data, [LOW_PERCENTILE, HIGH_PERCENTILE], axis=0)
        return cls(low=low, high=high)

    @property
    def dim(self) -> int:
        return self.low.shape[0]

    @property
    def span(self) -> np.ndarray:
        return np.maximum(self.high - self.low, MIN_SPAN)

    def _check(self, x: np.ndarray) -> None:
        if x.shape[-1] != self.dim:
            raise ValueError(f"expected last dimension {self.dim}, got shape {x.shape}")

    def normalize(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        self._check(x)
        return (2.0 * (x.astype(np.float64) - self.low) / self.span - 1.0).astype(x.dtype)

    def unnormalize(self, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y)
        self._check(y)
        return ((y.astype(np.float64) + 1.0) * self.span / 2.0 + self.low).astype(y.dtype)

    def to_dict(self) -> dict[str, Any]:
        return {"low": self.low.tolist(), "high": self.high.tolist(),
                "percentiles": [LOW_PERCENTILE, HIGH_PERCENTILE]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Normalizer":
        return cls(low=np.asarray(data["low"], dtype=np.float64), high=np.asarray(data["high"], dtype=np.float64))


@dataclass(frozen=True)
class NormStats:
    """What a checkpoint stores next to its weights: the action normaliser and, optionally, proprio's."""

    action: Normalizer
    proprio: Normalizer | None = None

    def to_dict(self) -> dict[str, Any]:
        out = {"action": self.action.to_dict()}
        if self.proprio is not None:
            out["proprio"] = self.proprio.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "NormStats":
        if "action" not in data:
            raise ValueError("normalisation stats have no 'action' entry")
        proprio = data.get("proprio")
        return cls(action=Normalizer.from_dict(data["action"]),
                   proprio=Normalizer.from_dict(proprio) if proprio is not None else None)
