"""A small convolutional visual encoder for from-scratch training on little data (``VisionConfig.kind="conv"``).

Why: a ViT trained from scratch on a few hundred demos at 64 px learns slowly (no locality prior), which
left SLIM-tiny leaning on proprio. A ResNet-style conv net has that prior built in and costs little on a CPU.

Layout (the total stride equals ``patch_size``, so ``VisionConfig.grid`` means the same for both kinds):

    stem      3x3 conv, stride 2, GroupNorm, ReLU
    stage 0   ``depth`` residual blocks at stride 1 (after the stem)
    stage k   a stride-2 residual block, then ``depth - 1`` more   (k = 1 .. log2(patch_size) - 1)
    norm      LayerNorm over channels of every cell

Channels double each stage and end at ``width``. Every cell of the final feature map is one dense "patch"
token of width ``width``, so the trunk, the IDM future slots and the FDM head see the same token counts as
with the ViT. GroupNorm (not BatchNorm): statistics per sample, so training with batch 32 and inference
with batch 1 behave alike, and no running buffers enter the EMA target copy.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from slim_policy.config import VisionConfig

INIT_STD = 0.02
MIN_CHANNELS = 16


def stage_channels(cfg: VisionConfig) -> list[int]:
    """Channels of each stage, the last one ``cfg.width``."""
    stages = cfg.patch_size.bit_length() - 1                   # log2(patch_size): one halving per stage
    return [max(MIN_CHANNELS, cfg.width >> (stages - 1 - i)) for i in range(stages)]


def _groups(channels: int, groups: int) -> int:
    """The largest group count <= ``groups`` that divides ``channels`` (GroupNorm needs a divisor)."""
    g = min(groups, channels)
    while channels % g:
        g -= 1
    return g


class ResidualBlock(nn.Module):
    """Two 3x3 convs with GroupNorm (pre-activation order is not needed at this depth); a strided or
    widening block projects its shortcut with a 1x1 conv."""

    def __init__(self, c_in: int, c_out: int, stride: int, groups: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False)
        self.norm1 = nn.GroupNorm(_groups(c_out, groups), c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1, bias=False)
        self.norm2 = nn.GroupNorm(_groups(c_out, groups), c_out)
        self.shortcut = (nn.Conv2d(c_in, c_out, 1, stride=stride, bias=False)
                         if stride != 1 or c_in != c_out else None)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skip = x if self.shortcut is None else self.shortcut(x)
        y = F.relu(self.norm1(self.conv1(x)))
        return F.relu(skip + self.norm2(self.conv2(y)))


class ConvEncoder(nn.Module):
    def __init__(self, cfg: VisionConfig):
        super().__init__()
        if cfg.patch_size < 2 or cfg.patch_size & (cfg.patch_size - 1):
            raise ValueError(f"the conv encoder's total stride (patch_size) must be a power of 2 >= 2, "
                             f"got {cfg.patch_size}")
        self.cfg = cfg
        chans = stage_channels(cfg)
        self.stem = nn.Sequential(nn.Conv2d(3, chans[0], 3, stride=2, padding=1, bias=False),
                                  nn.GroupNorm(_groups(chans[0], cfg.norm_groups), chans[0]), nn.ReLU())
        blocks, c_in = [], chans[0]
        for i, c in enumerate(chans):
            for j in range(cfg.depth):
                blocks.append(ResidualBlock(c_in, c, 2 if (i > 0 and j == 0) else 1, cfg.norm_groups))
                c_in = c
        self.blocks = nn.Sequential(*blocks)
        self.norm = nn.LayerNorm(cfg.width, eps=cfg.norm_eps)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, V, 3, S, S) normalised -> dense cell tokens (B, V, P, D), P = (S / patch_size)^2."""
        b, v, c, h, w = images.shape
        s = self.cfg.patch_size
        if h % s or w % s or h != w:
            raise ValueError(f"views must be square multiples of the total stride {s}, got {h}x{w}")
        x = self.blocks(self.stem(images.reshape(b * v, c, h, w)))                      # (BV, D, g, g)
        x = self.norm(x.flatten(2).transpose(1, 2))                                     # (BV, g*g, D)
        return x.reshape(b, v, x.shape[1], x.shape[2])                                  # (B, V, P, D)

    @torch.no_grad()
    def init_weights(self, generator: torch.Generator) -> None:
        """He init for the convs (ReLU nets); each block's last GroupNorm starts at zero scale, so every
        residual block begins as its shortcut and the deep path is switched on by training."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                fan_in = m.in_channels * m.kernel_size[0] * m.kernel_size[1]
                m.weight.normal_(0.0, (2.0 / fan_in) ** 0.5, generator=generator)
            elif isinstance(m, (nn.GroupNorm, nn.LayerNorm)):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        for block in self.blocks:
            nn.init.zeros_(block.norm2.weight)
