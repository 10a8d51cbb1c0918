"""The visual encoder g_psi: the DINOv2 ViT architecture built in code (no weights are downloaded).

Module and parameter names follow the official facebookresearch DINOv2 state dict (patch_embed.proj,
cls_token, pos_embed, mask_token, register_tokens, blocks.N.{norm1, attn.qkv, attn.proj, ls1.gamma, norm2,
mlp.fc1, mlp.fc2, ls2.gamma}, norm), so a real checkpoint loads by name (see vision_weights.py).
The forward returns the final-normed dense patch tokens of every view, without CLS and register tokens.
The 37 x 37 position table is resampled bicubically to the exact patch grid (16 x 16 at 224 px); the
official code reaches the same size through a scale factor with a 0.1 offset, a sub-pixel difference.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from slim_policy.vision_config import ViTConfig, register_vision_encoder

# DINOv2 was trained on ImageNet-normalised RGB.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
UINT8_MAX = 255.0
INIT_STD = 0.02


def resize_float(x: torch.Tensor, image_size: int) -> torch.Tensor:
    """float (N, 3, H, W) in [0, 1] -> (N, 3, S, S): the one resize every path uses (training, inference and
    the training frame cache), so they agree."""
    return F.interpolate(x, size=(image_size, image_size), mode="bilinear", antialias=True, align_corners=False)


def resize_frames(frames: np.ndarray, image_size: int) -> np.ndarray:
    """uint8 (T, H, W, 3) frames -> uint8 (T, S, S, 3) with ``resize_float``, rounded to the nearest grey
    level (so within half a level of what ``preprocess`` computes from the full-size frames)."""
    x = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float() / UINT8_MAX   # (T, 3, H, W)
    if x.shape[-2:] != (image_size, image_size):
        x = resize_float(x, image_size)
    out = (x * UINT8_MAX).round_().clamp_(0, UINT8_MAX).to(torch.uint8)                 # (T, 3, S, S)
    return np.ascontiguousarray(out.permute(0, 2, 3, 1).numpy())


def preprocess(images: torch.Tensor, image_size: int) -> torch.Tensor:
    """uint8 (B, V, H, W, 3) views -> ImageNet-normalised float (B, V, 3, S, S), resized when H, W != S."""
    if images.dim() != 5 or images.shape[-1] != 3:
        raise ValueError(f"expected uint8 views (B, V, H, W, 3), got {tuple(images.shape)}")
    b, v, h, w, _ = images.shape
    x = images.permute(0, 1, 4, 2, 3).reshape(b * v, 3, h, w).float() / UINT8_MAX       # (BV, 3, H, W)
    if (h, w) != (image_size, image_size):
        x = resize_float(x, image_size)                                                 # (BV, 3, S, S)
    mean = x.new_tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = x.new_tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return ((x - mean) / std).view(b, v, 3, image_size, image_size)


class PatchEmbed(nn.Module):
    def __init__(self, patch: int, width: int):
        super().__init__()
        self.proj = nn.Conv2d(3, width, kernel_size=patch, stride=patch)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)                                  # (N, P, D)


class LayerScale(nn.Module):
    def __init__(self, width: int, init: float):
        super().__init__()
        self.init = init
        self.gamma = nn.Parameter(torch.full((width,), init))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class Attention(nn.Module):
    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, t, d = x.shape
        qkv = self.qkv(x).view(n, t, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)  # (3, N, h, T, dh)
        out = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])                         # (N, h, T, dh)
        return self.proj(out.transpose(1, 2).reshape(n, t, d))                               # (N, T, D)


class Mlp(nn.Module):
    def __init__(self, width: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(width, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, cfg: ViTConfig):
        super().__init__()
        self.norm1 = nn.LayerNorm(cfg.width, eps=cfg.norm_eps)
        self.attn = Attention(cfg.width, cfg.heads)
        self.ls1 = LayerScale(cfg.width, cfg.layerscale_init)
        self.norm2 = nn.LayerNorm(cfg.width, eps=cfg.norm_eps)
        self.mlp = Mlp(cfg.width, int(cfg.width * cfg.mlp_ratio))
        self.ls2 = LayerScale(cfg.width, cfg.layerscale_init)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


@register_vision_encoder(ViTConfig)
class VisionTransformer(nn.Module):
    def __init__(self, cfg: ViTConfig):
        super().__init__()
        if not isinstance(cfg, ViTConfig):
            raise TypeError(f"VisionTransformer is built from its block (cfg.vision.encoder, a ViTConfig), "
                            f"got a {type(cfg).__name__}")
        self.cfg = cfg
        d = cfg.width
        self.patch_embed = PatchEmbed(cfg.patch_size, d)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, d))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + cfg.pos_grid ** 2, d))
        # Kept for checkpoint compatibility (DINOv2's masked-image objective); unused by SLIM's forward.
        self.mask_token = nn.Parameter(torch.zeros(1, d))
        self.register_tokens = nn.Parameter(torch.zeros(1, cfg.num_registers, d)) if cfg.num_registers else None
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.depth))
        self.norm = nn.LayerNorm(d, eps=cfg.norm_eps)

    def _pos_embed(self, grid: int) -> torch.Tensor:
        """Position table for a grid x grid patch layout, bicubically resampled when it differs."""
        cls_pos, patch_pos = self.pos_embed[:, :1], self.pos_embed[:, 1:]                # (1,1,D), (1,G*G,D)
        g, d = self.cfg.pos_grid, self.cfg.width
        if grid != g:
            patch_pos = patch_pos.reshape(1, g, g, d).permute(0, 3, 1, 2)               # (1, D, G, G)
            patch_pos = F.interpolate(patch_pos.float(), size=(grid, grid), mode="bicubic",
                                      align_corners=False).to(self.pos_embed.dtype)
            patch_pos = patch_pos.permute(0, 2, 3, 1).reshape(1, grid * grid, d)        # (1, g*g, D)
        return torch.cat([cls_pos, patch_pos], dim=1)                                   # (1, 1+g*g, D)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, V, 3, S, S) normalised -> dense patch tokens (B, V, P, D)."""
        b, v, c, h, w = images.shape
        p = self.cfg.patch_size
        if h % p or w % p or h != w:
            raise ValueError(f"views must be square multiples of the patch size {p}, got {h}x{w}")
        x = self.patch_embed(images.reshape(b * v, c, h, w))                            # (BV, P, D)
        cls = self.cls_token.expand(x.shape[0], -1, -1)                                 # (BV, 1, D)
        x = torch.cat([cls, x], dim=1) + self._pos_embed(h // p)                        # (BV, 1+P, D)
        if self.register_tokens is not None:
            regs = self.register_tokens.expand(x.shape[0], -1, -1)                      # (BV, R, D)
            x = torch.cat([x[:, :1], regs, x[:, 1:]], dim=1)                            # (BV, 1+R+P, D)
        for block in self.blocks:
            x = block(x)
        x = self.norm(x)[:, 1 + self.cfg.num_registers:]                                # (BV, P, D)
        return x.reshape(b, v, x.shape[1], x.shape[2])                                  # (B, V, P, D)

    @torch.no_grad()
    def init_weights(self, generator: torch.Generator) -> None:
        """Fresh random init for training from scratch (a loaded DINOv2 checkpoint overwrites it)."""
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.Conv2d)):
                nn.init.trunc_normal_(m.weight, std=INIT_STD, generator=generator)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
            elif isinstance(m, LayerScale):
                m.gamma.fill_(m.init)
        for t in (self.cls_token, self.pos_embed, self.register_tokens):
            if t is not None:
                nn.init.trunc_normal_(t, std=INIT_STD, generator=generator)
        nn.init.zeros_(self.mask_token)
