"""Training-only image augmentation: random shift (pad, then crop back at a random offset).

Why: trained from scratch on a few hundred demos, the encoder can memorise exact pixel positions; a shift
of a few pixels (DrQ-style) forces features that survive small camera offsets, at almost no cost. The
policy adapter never calls this, so inference sees the unshifted views.

The offsets are drawn per sample and per view from the caller's generator (the trainer seeds it from
(seed, step)), and the same offsets are applied to the views at t and t+H of a sample, so the Stage-1
forward-dynamics target is not asked to predict a shift it cannot see.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def shift_offsets(batch: int, views: int, pad: int, generator: torch.Generator) -> torch.Tensor:
    """(B, V, 2) integer (row, column) crop offsets in [0, 2 * pad]."""
    return torch.randint(0, 2 * pad + 1, (batch, views, 2), generator=generator)


def random_shift(images: torch.Tensor, offsets: torch.Tensor, pad: int) -> torch.Tensor:
    """images (B, V, 3, S, S) -> the same shape, each view edge-padded by ``pad`` and cropped at its offset."""
    if pad == 0:
        return images
    b, v, c, s, _ = images.shape
    padded = F.pad(images.reshape(b * v, c, s, s), (pad, pad, pad, pad), mode="replicate")   # (BV, 3, S+2p, S+2p)
    rows = offsets.reshape(b * v, 2).tolist()
    crops = [padded[i, :, r:r + s, q:q + s] for i, (r, q) in enumerate(rows)]
    return torch.stack(crops).view(b, v, c, s, s)
