"""The optimiser recipe: AdamW over (component x decay) parameter groups (the learning-rate schedule is in schedule.py).

Components (each with its own peak rate, see TrainConfig), as the paper's appendix defines them:
  vision  ``vision.*``, the visual encoder g_psi (paper: 86.58M at 1e-5);
  action  "the action model" (paper: 385.56M at 1e-4): the whole MoT trunk (both streams) plus every
          interface around it: observation/state/language projections, future slots, registers, position
          tables, the action encoder, flow-time MLP, objective embeddings, the velocity and future-latent
          heads (the 7.60M of "action/state interfaces, token embeddings, conditioning projections, heads");
  rest    trainable parameters outside both (paper: 2.5e-5). SlimModel has none: a module added later
          lands here until it is named below, so the choice of its rate is never made silently.
Decay follows slim_policy.params.takes_decay (matrices only). Group order and parameter order are fixed
(model order), so an optimiser state saved by one process loads into another by index.
"""
from __future__ import annotations

import torch
from torch import nn

from slim_policy.params import takes_decay
from slim_policy.train.config import TrainConfig

COMPONENTS = ("action", "vision", "rest")
# Top-level SlimModel attributes that make up the action model besides the trunk.
_INTERFACES = ("obs_proj", "proprio_proj", "future_slots", "obs_pos", "action_encoder", "registers", "act_pos",
               "lang_proj", "lang_pos", "time_mlp", "objective_embed", "velocity_head", "future_head")


def component_of(name: str) -> str:
    top = name.split(".", 1)[0]
    if top == "vision":
        return "vision"
    if top == "trunk" or top in _INTERFACES:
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
