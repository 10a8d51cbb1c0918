"""Training objectives. Stage 1: 0.125 * L_IDM + 1.0 * L_FDM (weights from the config). Stage 2: flow matching.

All flow-matching losses use slim_policy.flow (the one place that states the time convention). Randomness
(tau and eps) comes from the explicit generator, never the global RNG.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from slim_policy.ema import EmaEncoder
from slim_policy.flow import interpolate, sample_tau, target_velocity
from slim_policy.model import SlimModel


@dataclass
class Batch:
    images: torch.Tensor              # (B, V, 3, S, S) preprocessed views at t
    proprio: torch.Tensor             # (B, P)
    actions: torch.Tensor             # (B, H, A) normalised chunk a_t .. a_{t+H-1}
    lang: torch.Tensor                # (B, L, Dl) frozen language embeddings
    lang_mask: torch.Tensor           # (B, L) bool
    future_images: torch.Tensor | None = None   # (B, V, 3, S, S) views at t+H (Stage 1 only)


def flow_matching_loss(model: SlimModel, objective: str, latent: torch.Tensor, batch: Batch,
                       generator: torch.Generator | None, future: torch.Tensor | None = None) -> torch.Tensor:
    cfg, actions = model.cfg, batch.actions
    tau = sample_tau(actions.shape[0], cfg.tau_sampler, generator, actions.device,
                     cfg.tau_beta_alpha, cfg.tau_beta_max)                              # (B,)
    noise = torch.randn(actions.shape, generator=generator, device=actions.device).to(actions.dtype)
    _, act_out = model(objective, latent, batch.proprio, interpolate(actions, noise, tau), tau,
                       batch.lang, batch.lang_mask, future)
    return F.mse_loss(model.velocity(act_out).float(), target_velocity(actions, noise).float())


def future_latent_loss(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L1 between feature-LayerNormed prediction and stop-gradient target (B, Nz, Dv)."""
    d = prediction.shape[-1]
    return (F.layer_norm(prediction.float(), (d,)) - F.layer_norm(target.detach().float(), (d,))).abs().mean()


def fdm_loss(model: SlimModel, latent: torch.Tensor, batch: Batch, target: torch.Tensor) -> torch.Tensor:
    """Clean actions (tau = 1) in the action stream, M_z in the slots; predict Z_{t+H}."""
    tau = torch.ones(batch.actions.shape[0], device=batch.actions.device)               # (B,)
    obs_out, _ = model("fdm", latent, batch.proprio, batch.actions, tau, batch.lang, batch.lang_mask)
    return future_latent_loss(model.future_prediction(obs_out), target)


def stage1_loss(model: SlimModel, ema: EmaEncoder, batch: Batch,
                generator: torch.Generator | None) -> dict[str, torch.Tensor]:
    if batch.future_images is None:
        raise ValueError("Stage 1 needs future_images (the views at t+H)")
    # One online pass over both times. The IDM condition is the online encoder's future latent (gradients
    # flow, as in the public code); the FDM target comes from the EMA encoder, against collapse.
    both = model.encode_views(torch.cat([batch.images, batch.future_images]))           # (2B, Nc, Dv)
    latent, future = both.chunk(2)                                                      # 2 x (B, Nc, Dv)
    target = ema(batch.future_images)                                                   # (B, Nz, Dv)
    idm = flow_matching_loss(model, "idm", latent, batch, generator, future=future)
    fdm = fdm_loss(model, latent, batch, target)
    loss = model.cfg.idm_weight * idm + model.cfg.fdm_weight * fdm
    return {"loss": loss, "idm": idm.detach(), "fdm": fdm.detach()}


def stage2_loss(model: SlimModel, batch: Batch, generator: torch.Generator | None) -> dict[str, torch.Tensor]:
    latent = model.encode_views(batch.images)                                           # (B, Nc, Dv)
    loss = flow_matching_loss(model, "policy", latent, batch, generator)
    return {"loss": loss, "policy": loss.detach()}
