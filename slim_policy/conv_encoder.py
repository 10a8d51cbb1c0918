"""A small convolutional visual encoder for from-scratch training on little data (``ConvConfig``, kind "conv").

Why: a ViT trained from scratch on a few hundred demos at 64 px learns slowly (no locality prior), which
left SLIM-tiny leaning on proprio. A ResNet-style conv net has that prior built in and costs little on a CPU.

Layout (the total stride is ``stride``, the block's token stride, so ``VisionConfig.grid`` counts its cells):

    stem      3x3 conv, stride 2, GroupNorm, ReLU
    stage 0   ``depth`` residual blocks at stride 1 (after the stem)
    stage k   a stride-2 residual block, then ``depth - 1`` more   (k = 1 .. log2(stride) - 1)
    keypoints (``keypoints > 0``) a spatial softmax over the stride-``keypoint_stride`` feature map
    norm      LayerNorm over channels of every cell

Channels double each stage and end at ``width``. Every cell of the final feature map is one dense "patch"
token of width ``width``, so the trunk, the IDM future slots and the FDM head see the same token counts as
with the ViT. With ``keypoints = K`` each view gains one more token: a 1x1 conv turns the feature map at
stride ``keypoint_stride`` into K heat maps, a softmax over positions (learned temperature) makes each a
distribution, and the K expected (x, y) image coordinates are projected to one token. Why: at stride 16 a
cell is 16 px wide, and the trunk must otherwise learn where an object is from which cell lights up and
that cell's position embedding; a keypoint hands it the coordinates themselves, at sub-cell precision (the
spatial-softmax readout of Levine et al. 2016 and robomimic's image encoders).

GroupNorm (not BatchNorm): statistics per sample, so training with batch 32 and inference with batch 1
behave alike, and no running buffers enter the EMA target copy.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from slim_policy.vision_config import ConvConfig, register_vision_encoder

INIT_STD = 0.02
MIN_CHANNELS = 16


def stage_channels(cfg: ConvConfig) -> list[int]:
    """Channels of each stage, the last one ``cfg.width``."""
    stages = cfg.stride.bit_length() - 1                       # log2(stride): one halving per stage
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


class SpatialSoftmaxKeypoints(nn.Module):
    """Feature map (N, C, h, w) -> K expected image coordinates (N, 2K) in [-1, 1] (x right, y down)."""

    def __init__(self, channels: int, keypoints: int):
        super().__init__()
        self.heat = nn.Conv2d(channels, keypoints, 1)
        self.log_temperature = nn.Parameter(torch.zeros(()))     # softmax(heat / T), T = exp(this), learned

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        n, _, h, w = features.shape
        heat = self.heat(features).flatten(2) / self.log_temperature.exp()                 # (N, K, h*w)
        prob = torch.softmax(heat, dim=-1).view(n, -1, h, w)                                # (N, K, h, w)
        xs = torch.linspace(-1 + 1 / w, 1 - 1 / w, w, device=features.device, dtype=prob.dtype)  # cell centres
        ys = torch.linspace(-1 + 1 / h, 1 - 1 / h, h, device=features.device, dtype=prob.dtype)
        ex = (prob.sum(2) * xs).sum(-1)                                                     # (N, K)
        ey = (prob.sum(3) * ys).sum(-1)                                                     # (N, K)
        return torch.cat([ex, ey], dim=-1)                                                  # (N, 2K)


@register_vision_encoder(ConvConfig)
class ConvEncoder(nn.Module):
    def __init__(self, cfg: ConvConfig):        # the block validated the stride and the keypoint stride
        super().__init__()
        if not isinstance(cfg, ConvConfig):
            raise TypeError(f"ConvEncoder is built from its block (cfg.vision.encoder, a ConvConfig), "
                            f"got a {type(cfg).__name__}")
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
        if cfg.keypoints:
            stage = cfg.keypoint_stride.bit_length() - 2          # stride 2 is stage 0, each stage halves
            self.keypoint_after = (stage + 1) * cfg.depth - 1     # index of that stage's last block
            self.keypoints = SpatialSoftmaxKeypoints(chans[stage], cfg.keypoints)
            self.keypoint_proj = nn.Linear(2 * cfg.keypoints, cfg.width)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, V, 3, S, S) normalised -> tokens (B, V, P, D): the (S / stride)^2 cells, then the
        keypoint token when ``keypoints > 0`` (P = ``VisionConfig.patches_per_view``)."""
        b, v, c, h, w = images.shape
        s = self.cfg.stride
        if h % s or w % s or h != w:
            raise ValueError(f"views must be square multiples of the total stride {s}, got {h}x{w}")
        x = self.stem(images.reshape(b * v, c, h, w))
        coords = None
        for i, block in enumerate(self.blocks):
            x = block(x)
            if self.cfg.keypoints and i == self.keypoint_after:
                coords = self.keypoints(x)                                              # (BV, 2K)
        x = x.flatten(2).transpose(1, 2)                                                # (BV, g*g, D)
        if coords is not None:
            x = torch.cat([x, self.keypoint_proj(coords)[:, None]], dim=1)              # (BV, g*g+1, D)
        x = self.norm(x)
        return x.reshape(b, v, x.shape[1], x.shape[2])                                  # (B, V, P, D)

    @torch.no_grad()
    def init_weights(self, generator: torch.Generator) -> None:
        """He init for the convs (ReLU nets); each block's last GroupNorm starts at zero scale, so every
        residual block begins as its shortcut and the deep path is switched on by training."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                fan_in = m.in_channels * m.kernel_size[0] * m.kernel_size[1]
                m.weight.normal_(0.0, (2.0 / fan_in) ** 0.5, generator=generator)
            elif isinstance(m, nn.Linear):
                nn.init.trunc_normal_(m.weight, std=INIT_STD, generator=generator)
                nn.init.zeros_(m.bias)
            elif isinstance(m, (nn.GroupNorm, nn.LayerNorm)):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        for block in self.blocks:
            nn.init.zeros_(block.norm2.weight)
        if self.cfg.keypoints:
            nn.init.zeros_(self.keypoints.log_temperature)
            nn.init.zeros_(self.keypoints.heat.bias)
