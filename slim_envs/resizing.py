"""The one image resize of the benchmark's exports: what a view becomes at another size.

The exports (``slim-envs demos export --image-size N``) and the policies that must see exactly what they
were trained on (the ``lerobot:`` adapter) share it, so a frame resized at evaluation equals the frame the
dataset holds."""
from __future__ import annotations

import cv2
import numpy as np


def resize(frames: np.ndarray, size: int) -> np.ndarray:
    """(T, S, S, 3) uint8 -> (T, size, size, 3) by area averaging; the same array when it already has that
    size."""
    if frames.shape[1:3] == (size, size):
        return frames
    out = np.empty((len(frames), size, size, 3), np.uint8)
    for t, frame in enumerate(frames):
        out[t] = cv2.resize(frame, (size, size), interpolation=cv2.INTER_AREA)
    return out
