"""Parameter breakdown in the paper's categories, counted on the `meta` device (no memory, instant).

Categories: visual encoder (``vision.*``), MoT trunk (``trunk.*``: the blocks and the two final norms),
interfaces and heads (everything else: projections, future slots, registers, position tables, the action
encoder, time MLP, objective embeddings, language projection, velocity and future-latent heads).
The frozen language encoder is excluded, as in the paper; the EMA target encoder is reported separately
(it is a copy of the visual encoder that exists during Stage 1 only).

Weight decay: only matrices (ndim >= 2) decay; biases, norm weights and LayerScale gammas do not.
The paper's 471.58M / 0.56M split is matched by counting only tensors named ``*.bias`` as no-decay (the
norm and LayerScale vectors, 0.06M, land on the decay side there); both splits are reported.
"""
from __future__ import annotations

from typing import Iterable

import torch
from torch import nn

from slim_policy.config import SlimConfig
from slim_policy.model import SlimModel

MILLION = 1e6


def takes_decay(param: torch.Tensor) -> bool:
    return param.dim() >= 2


def decay_groups(model: nn.Module, weight_decay: float) -> list[dict]:
    """AdamW parameter groups: decay on matrices only."""
    params = [p for p in model.parameters() if p.requires_grad]
    return [{"params": [p for p in params if takes_decay(p)], "weight_decay": weight_decay},
            {"params": [p for p in params if not takes_decay(p)], "weight_decay": 0.0}]


def _count(params: Iterable[torch.Tensor]) -> int:
    return sum(p.numel() for p in params)


def breakdown(cfg: SlimConfig) -> dict[str, int]:
    with torch.device("meta"):
        model = SlimModel(cfg)
    named = list(model.named_parameters())
    vision = _count(p for n, p in named if n.startswith("vision."))
    trunk = _count(p for n, p in named if n.startswith("trunk."))
    total = _count(p for _, p in named)
    no_decay = _count(p for _, p in named if not takes_decay(p))
    bias_only = _count(p for n, p in named if n.endswith(".bias"))
    return {
        "visual_encoder": vision,
        "mot_trunk": trunk,
        "interfaces_and_heads": total - vision - trunk,
        "trainable_total": total,
        "decay": total - no_decay,
        "no_decay": no_decay,
        "paper_split_decay": total - bias_only,
        "paper_split_no_decay": bias_only,
        "ema_target_encoder": vision,
    }


# (key, label, the paper's figure in millions or None)
ROWS = (
    ("visual_encoder", "visual encoder (ViT, DINOv2 layout)", 86.58),
    ("mot_trunk", "MoT interaction trunk", 377.96),
    ("interfaces_and_heads", "interfaces, token embeddings, conditioning, heads", 7.60),
    ("trainable_total", "trainable policy total", 472.14),
    ("decay", "  weight decay (matrices)", None),
    ("no_decay", "  no decay (biases, norms, LayerScale)", None),
    ("paper_split_decay", "  paper's split: decay (all but *.bias)", 471.58),
    ("paper_split_no_decay", "  paper's split: no decay (*.bias only)", 0.56),
    ("ema_target_encoder", "frozen EMA target encoder (Stage 1 only)", 86.58),
)


def format_table(cfg: SlimConfig, counts: dict[str, int]) -> str:
    compare = cfg.name == "paper"
    head = f"{'component':<52}{'params':>14}{'M':>10}" + (f"{'paper M':>10}{'diff':>9}" if compare else "")
    lines = [f"SLIM parameter breakdown, preset {cfg.name!r} (frozen language encoder excluded)", head,
             "-" * len(head)]
    for key, label, paper in ROWS:
        n = counts[key]
        line = f"{label:<52}{n:>14,}{n / MILLION:>10.2f}"
        if compare and paper is not None:
            line += f"{paper:>10.2f}{100 * (n / MILLION - paper) / paper:>+8.2f}%"
        lines.append(line)
    return "\n".join(lines)
