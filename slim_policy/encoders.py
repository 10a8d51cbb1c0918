"""The vision-encoder seam: ``VisionConfig.kind`` names the module that turns views into dense tokens.

Both kinds take preprocessed views (B, V, 3, S, S) and return (B, V, patches_per_view, width) and have
``init_weights(generator)``, so the model, the EMA target and the objectives never ask which one they hold.
"""
from __future__ import annotations

from torch import nn

from slim_policy.config import VisionConfig
from slim_policy.conv_encoder import ConvEncoder
from slim_policy.vision import VisionTransformer

ENCODERS: dict[str, type[nn.Module]] = {"vit": VisionTransformer, "conv": ConvEncoder}


def build_vision_encoder(cfg: VisionConfig) -> nn.Module:
    return ENCODERS[cfg.kind](cfg)
