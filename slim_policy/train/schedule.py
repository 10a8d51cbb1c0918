"""Learning-rate schedule: linear warmup, then a half cosine down to a floor (per group, from its peak).

A pure function of the step: resuming needs no scheduler state beyond the step counter.
"""
from __future__ import annotations

import math

import torch


def learning_rate(step: int, warmup: int, total: int, base: float, floor: float) -> float:
    """Learning rate of optimiser step ``step`` (0-based): linear warmup from base/warmup to base over
    ``warmup`` steps, then a half cosine from base to ``floor`` at the last step ``total - 1``."""
    if step < warmup:
        return base * (step + 1) / warmup
    span = max(total - 1 - warmup, 1)
    progress = min((step - warmup) / span, 1.0)
    return floor + 0.5 * (base - floor) * (1.0 + math.cos(math.pi * progress))


def set_learning_rates(optimizer: torch.optim.Optimizer, step: int, warmup: int, total: int,
                       floor: float) -> dict[str, float]:
    """Apply the schedule for ``step`` to every group; returns {group name: lr}. The schedule is a pure
    function of the step."""
    out = {}
    for group in optimizer.param_groups:
        group["lr"] = learning_rate(step, warmup, total, group["base_lr"], floor)
        out[group["name"]] = group["lr"]
    return out
