"""Training-only image augmentation: random shift (pad, then crop back at a random offset) and photometric
jitter (brightness, contrast, saturation, hue).

Why: trained from scratch on a few hundred demos, the encoder can memorise exact pixel positions; a shift
of a few pixels (DrQ-style) forces features that survive small camera offsets, at almost no cost. The
policy adapter never calls this, so inference sees the unshifted views.

The offsets are drawn per sample and per view from the caller's generator (the trainer seeds it from
(seed, step)), and the same offsets are applied to the views at t and t+H of a sample, so the Stage-1
forward-dynamics target is not asked to predict a shift it cannot see.

Photometric jitter: every SLIM entry scored 0 under the background condition, whose table and wall
textures the demos never show. Jittering colour (the official implementation's image augmentation:
brightness 0.3, contrast 0.3, saturation 0.2, hue 0.05) teaches features that survive other colours; the
held-out textures themselves stay held out. Factors are drawn per sample and per view, applied in RGB
space in a fixed order (brightness, contrast, saturation, hue), and the result is clamped to [0, 1].
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from slim_policy.vision import IMAGENET_MEAN, IMAGENET_STD

# Rec. 601 luma weights (grey level of an RGB pixel) and the RGB <-> YIQ pair used to turn the hue: a
# rotation of the (I, Q) chroma plane by 2 pi h leaves luma alone.
_LUMA = (0.299, 0.587, 0.114)
_RGB_TO_YIQ = ((0.299, 0.587, 0.114), (0.596, -0.274, -0.322), (0.211, -0.523, 0.312))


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


def jitter_factors(batch: int, views: int, jitter: tuple[float, float, float, float],
                   generator: torch.Generator) -> torch.Tensor:
    """(B, V, 4) brightness, contrast and saturation factors in [1-x, 1+x] and hue shifts in [-x, x] turns."""
    u = torch.rand(batch, views, 4, generator=generator) * 2 - 1                          # U(-1, 1)
    spread = torch.tensor(jitter, dtype=u.dtype)
    return u * spread + torch.tensor([1.0, 1.0, 1.0, 0.0])


def _grey(x: torch.Tensor) -> torch.Tensor:
    w = x.new_tensor(_LUMA).view(1, 3, 1, 1)
    return (x * w).sum(1, keepdim=True)                                                 # (N, 1, S, S)


def _turn_hue(x: torch.Tensor, turns: torch.Tensor) -> torch.Tensor:
    to_yiq = x.new_tensor(_RGB_TO_YIQ)
    yiq = torch.einsum("ij,njhw->nihw", to_yiq, x)
    angle = 2 * math.pi * turns.to(x.dtype)                                             # (N,)
    cos, sin = angle.cos().view(-1, 1, 1), angle.sin().view(-1, 1, 1)
    i, q = yiq[:, 1] * cos - yiq[:, 2] * sin, yiq[:, 1] * sin + yiq[:, 2] * cos
    return torch.einsum("ij,njhw->nihw", torch.linalg.inv(to_yiq), torch.stack([yiq[:, 0], i, q], 1))


def photometric(images: torch.Tensor, factors: torch.Tensor) -> torch.Tensor:
    """ImageNet-normalised views (B, V, 3, S, S) jittered by ``factors`` (B, V, 4) -> the same shape."""
    b, v, c, s, _ = images.shape
    mean = images.new_tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = images.new_tensor(IMAGENET_STD).view(1, 3, 1, 1)
    x = images.reshape(b * v, c, s, s) * std + mean                                     # RGB in [0, 1]
    f = factors.reshape(b * v, 4).to(x.dtype)
    x = (x * f[:, 0].view(-1, 1, 1, 1)).clamp(0, 1)
    grey_mean = _grey(x).mean((2, 3), keepdim=True)
    x = ((x - grey_mean) * f[:, 1].view(-1, 1, 1, 1) + grey_mean).clamp(0, 1)
    grey = _grey(x)
    x = ((x - grey) * f[:, 2].view(-1, 1, 1, 1) + grey).clamp(0, 1)
    x = _turn_hue(x, f[:, 3]).clamp(0, 1)
    return ((x - mean) / std).view(b, v, c, s, s)
