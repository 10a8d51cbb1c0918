"""The optimiser recipe: AdamW over (component x decay) parameter groups (the learning-rate schedule is in schedule.py).

Components (each with its own peak rate, see TrainConfig):
  vision  ``vision.*``, the visual encoder g_psi;
  action  the action stream: the action half of every MoT block (``trunk.blocks.N.act.*``) and its final
          norm, the action encoder, action registers and positions, the flow-time MLP, the velocity head;
  rest    everything else: the observation half of the trunk, observation/state/language interfaces,
          future slots, objective embeddings, the future-latent (FDM) head.
Decay follows slim_policy.params.takes_decay (matrices only). Group order and parameter order are fixed
(model order), so an optimiser state saved by one process loads into another by index.
"""
from __future__ import annotations

import torch
from torch import nn

from slim_policy.params import takes_decay
from slim_policy.train.config import TrainConfig

COMPONENTS = ("action", "vision", "rest")
_ACTION_PREFIXES = ("action_encoder.", "registers", "act_pos", "time_mlp.", "velocity_head.", "trunk.act_norm.")


def component_of(name: str) -> str:
    if name.startswith("vision."):
        return "vision"
    if name.startswith(_ACTION_PREFIXES) or (name.startswith("trunk.blocks.") and ".act." in name):
        return "action"
    return "rest"


def param_groups(model: nn.Module, cfg: TrainConfig) -> list[dict]:
    """Non-empty AdamW groups named ``<component>/<decay|no_decay>``, trainable parameters only."""
    lrs = cfg.group_lrs()
    groups = {(c, d): [] for c in COMPONENTS for d in (True, False)}
    names = {(c, d): [] for c in COMPONENTS for d in (True, False)}
    for name, p in model.named_parameters():
        if p.requires_grad:
            key = (component_of(name), takes_decay(p))
            groups[key].append(p)
            names[key].append(name)
    return [{"params": ps, "param_names": names[key], "name": f"{key[0]}/{'decay' if key[1] else 'no_decay'}",
             "base_lr": lrs[key[0]], "lr": lrs[key[0]], "weight_decay": cfg.weight_decay if key[1] else 0.0}
            for key, ps in groups.items() if ps]


def build_optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.AdamW:
    return torch.optim.AdamW(param_groups(model, cfg), betas=cfg.betas, eps=cfg.eps)
