"""The vision-encoder seam: the block in ``VisionConfig.encoder`` names the module that turns views into
dense tokens (its kind's registered encoder), and that module is built from the block alone.

Every kind takes preprocessed views (B, V, 3, S, S), returns (B, V, patches_per_view, width) and has
``init_weights(generator)``, so the model, the EMA target and the objectives never ask which one they hold.
"""
from __future__ import annotations

from torch import nn

# Imported for their registrations (each encoder class registers its kind where it is defined).
from slim_policy import conv_encoder, vision  # noqa: F401
from slim_policy.vision_config import VISION_ENCODERS, VisionConfig


def build_vision_encoder(cfg: VisionConfig) -> nn.Module:
    return VISION_ENCODERS[cfg.kind](cfg.encoder)
