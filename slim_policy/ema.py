"""The EMA target encoder of Stage 1: a momentum copy of the visual encoder that makes FDM targets.

It is deliberately NOT a submodule of SlimModel: it never appears in the policy's parameters, optimiser or
checkpoint (it is not kept after Stage 1), and it receives no gradients (requires_grad is off and it only
runs under no_grad). Call ``update`` after every optimiser step.
"""
from __future__ import annotations

import copy

import torch
from torch import nn



class EmaEncoder(nn.Module):
    def __init__(self, online: nn.Module, momentum: float):
        super().__init__()
        if not 0.0 <= momentum <= 1.0:
            raise ValueError(f"EMA momentum must be in [0, 1], got {momentum}")
        self.momentum = momentum
        self.encoder = copy.deepcopy(online).requires_grad_(False)
        self.eval()

    def train(self, mode: bool = True) -> "EmaEncoder":
        return super().train(False)      # the target is always in eval mode

    @torch.no_grad()
    def update(self, online: nn.Module) -> None:
        """target <- m * target + (1 - m) * online, parameter by parameter (buffers copied)."""
        for tgt, src in zip(self.encoder.parameters(), online.parameters(), strict=True):
            tgt.lerp_(src.detach().to(tgt.dtype), 1.0 - self.momentum)
        for tgt, src in zip(self.encoder.buffers(), online.buffers(), strict=True):
            tgt.copy_(src)

    @torch.no_grad()
    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Preprocessed views (B, V, 3, S, S) -> stop-gradient latent (B, V*P, Dv)."""
        return self.encoder(images).flatten(1, 2)
