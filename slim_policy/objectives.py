"""Training objectives. Stage 1: 0.125 * L_IDM + 1.0 * L_FDM (weights from the config). Stage 2: flow matching.

All flow-matching losses use slim_policy.flow (the one place that states the time convention). Randomness
(tau and eps) comes from the explicit generator, never the global RNG, unless the batch carries pre-drawn
``tau``/``noise``: the trainer draws them per global batch, so a sample's randomness does not depend on how
the batch is split across data-parallel processes.

Every loss is a mean over samples of a per-sample mean, so a batch split into equal shards and averaged
(as DistributedDataParallel averages gradients) gives the same value as the whole batch.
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
    action_mask: torch.Tensor | None = None     # (B, H) bool, True = a real action; False = padding past the
                                                # demo's end, left out of the flow-matching loss
    tau: torch.Tensor | None = None             # (B,) pre-drawn flow times (else drawn from the generator);
                                                # (K, B) in Stage 2: K flow samples per observation
    noise: torch.Tensor | None = None           # (B, H, A) pre-drawn eps (else drawn from the generator);
                                                # (K, B, H, A) with a (K, B) tau
    latent: torch.Tensor | None = None          # (B, Nc, Dv) view latents computed before (Stage 2 with a frozen
                                                # encoder: slim_policy.train.latent_cache); images are then unused


def flow_matching_loss(model: SlimModel, objective: str, latent: torch.Tensor, batch: Batch,
                       generator: torch.Generator | None, future: torch.Tensor | None = None) -> torch.Tensor:
    cfg, actions = model.cfg, batch.actions
    tau = batch.tau if batch.tau is not None else sample_tau(
        actions.shape[0], cfg.tau_sampler, generator, actions.device, cfg.tau_beta_alpha, cfg.tau_beta_max)  # (B,)
    noise = batch.noise if batch.noise is not None else torch.randn(
        actions.shape, generator=generator, device=actions.device)                      # (B, H, A)
    noise = noise.to(actions.dtype)
    _, act_out = model(objective, latent, batch.proprio, interpolate(actions, noise, tau), tau,
                       batch.lang, batch.lang_mask, future)
    if batch.action_mask is None:
        return (model.velocity(act_out).float() - target_velocity(actions, noise).float()).pow(2).mean()
    return masked_velocity_error(model.velocity(act_out), actions, noise, batch.action_mask).mean()


def masked_velocity_error(velocity: torch.Tensor, actions: torch.Tensor, noise: torch.Tensor,
                          action_mask: torch.Tensor | None) -> torch.Tensor:
    """(B,) per-sample mean squared velocity error over the real (unpadded) actions."""
    err = (velocity.float() - target_velocity(actions, noise).float()).pow(2)           # (B, H, A)
    if action_mask is None:
        return err.mean((1, 2))
    mask = action_mask.to(err.dtype)[..., None]                                         # (B, H, 1)
    return (err * mask).sum((1, 2)) / (mask.sum((1, 2)) * err.shape[-1]).clamp_min(1.0)


def multi_sample_policy_loss(model: SlimModel, latent: torch.Tensor, batch: Batch) -> torch.Tensor:
    """Policy flow matching with K (tau, eps) draws per observation: the observation stream runs once
    (``build_cache``; in the policy branch no observation row sees an action, so this is the same function
    as the joint pass) and only the small action stream runs K times. Same expectation as K = 1, with
    less variance per observation for little extra compute. Mean over samples of a per-sample mean."""
    tau, noise, actions = batch.tau, batch.noise.to(batch.actions.dtype), batch.actions   # (K, B), (K, B, H, A)
    cache = model.build_cache(latent, batch.proprio, batch.lang, batch.lang_mask)
    per_sample = torch.stack([
        masked_velocity_error(model.cached_velocity(cache, interpolate(actions, noise[k], tau[k]), tau[k]),
                              actions, noise[k], batch.action_mask)
        for k in range(tau.shape[0])])                                                  # (K, B)
    return per_sample.mean()


def future_latent_loss(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L1 between feature-LayerNormed prediction and stop-gradient target (B, Nz, Dv)."""
    d = prediction.shape[-1]
    return (F.layer_norm(prediction.float(), (d,)) - F.layer_norm(target.detach().float(), (d,))).abs().mean()


def fdm_prediction(model: SlimModel, latent: torch.Tensor, batch: Batch) -> torch.Tensor:
    """Clean actions (tau = 1) in the action stream, M_z in the slots -> predicted Z_{t+H} (B, Nz, Dv)."""
    tau = torch.ones(batch.actions.shape[0], device=batch.actions.device)               # (B,)
    obs_out, _ = model("fdm", latent, batch.proprio, batch.actions, tau, batch.lang, batch.lang_mask)
    return model.future_prediction(obs_out)


def fdm_loss(model: SlimModel, latent: torch.Tensor, batch: Batch, target: torch.Tensor) -> torch.Tensor:
    return future_latent_loss(fdm_prediction(model, latent, batch), target)


def stage1_loss(model: SlimModel, ema: EmaEncoder | None, batch: Batch,
                generator: torch.Generator | None) -> dict[str, torch.Tensor]:
    """Returns the loss, its two terms and, detached for diagnostics, the online future latent
    ``future`` (B, Nc, Dv), the FDM target ``fdm_target`` and prediction ``fdm_prediction`` (B, Nz, Dv).
    ``ema=None`` is the no-EMA ablation: the target is the online encoder's own (stop-gradient) Z_{t+H}."""
    if batch.future_images is None:
        raise ValueError("Stage 1 needs future_images (the views at t+H)")
    # One online pass over both times. The IDM condition is the online encoder's future latent (gradients
    # flow, as in the public code); the FDM target comes from the EMA encoder, against collapse.
    both = model.encode_views(torch.cat([batch.images, batch.future_images]))           # (2B, Nc, Dv)
    latent, future = both.chunk(2)                                                      # 2 x (B, Nc, Dv)
    target = ema(batch.future_images) if ema is not None else future.detach()           # (B, Nz, Dv)
    idm = flow_matching_loss(model, "idm", latent, batch, generator, future=future)
    prediction = fdm_prediction(model, latent, batch)                                   # (B, Nz, Dv)
    fdm = future_latent_loss(prediction, target)
    loss = model.cfg.idm_weight * idm + model.cfg.fdm_weight * fdm
    return {"loss": loss, "idm": idm.detach(), "fdm": fdm.detach(), "future": future.detach(),
            "fdm_target": target.detach(), "fdm_prediction": prediction.detach()}


def stage2_loss(model: SlimModel, batch: Batch, generator: torch.Generator | None,
                frozen_vision: bool = False) -> dict[str, torch.Tensor]:
    """``frozen_vision``: the encoder is not trained, so its forward runs without autograd (no graph kept,
    no backward through it). A batch carrying ``latent`` skips the encoder altogether."""
    if batch.latent is not None:
        latent = batch.latent                                                           # (B, Nc, Dv)
    elif frozen_vision:
        with torch.no_grad():
            latent = model.encode_views(batch.images)
    else:
        latent = model.encode_views(batch.images)
    if batch.tau is not None and batch.tau.dim() == 2:                                  # (K, B) draws
        loss = multi_sample_policy_loss(model, latent, batch)
    else:
        loss = flow_matching_loss(model, "policy", latent, batch, generator)
    return {"loss": loss, "policy": loss.detach()}
