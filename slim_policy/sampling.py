"""Policy inference: noise -> action chunk with one of the shared integrators (slim_policy.flow).

The cached path computes the observation/language side once (its per-block K/V) and runs only the action
stream at each of the ``num_flow_steps`` steps; the uncached path reruns the full joint trunk per step. They
compute the same function (a test holds them equal); the uncached one exists as the reference.
"""
from __future__ import annotations

import torch

from slim_policy.flow import integrate
from slim_policy.model import SlimModel
from slim_policy.vision import preprocess


def initial_noise(model: SlimModel, batch: int, generator: torch.Generator | None,
                  device: torch.device, scale: float = 1.0) -> torch.Tensor:
    """float32 whatever the model's dtype: the Euler sum is accumulated at full precision. ``scale`` < 1
    starts the flow nearer the middle of the noise distribution (a sampling temperature): the samples move
    toward the conditional mode, trading diversity for precision; 1.0 is the trained distribution."""
    cfg = model.cfg
    # x * 1.0 is exact, so the default draws the same bits as before the scale existed
    return scale * torch.randn(batch, cfg.horizon, cfg.action_dim, generator=generator, device=device)  # (B, H, A)


@torch.no_grad()
def sample_actions(model: SlimModel, latent: torch.Tensor, proprio: torch.Tensor, lang: torch.Tensor,
                   lang_mask: torch.Tensor, generator: torch.Generator | None = None,
                   noise: torch.Tensor | None = None, cached: bool = True,
                   noise_scale: float = 1.0, flow_steps: int | None = None,
                   integrator: str = "euler") -> torch.Tensor:
    """Z_t (B, Nc, Dv), proprio (B, P), language (B, L, Dl) + mask -> normalised chunk (B, H, A).
    ``flow_steps`` overrides the config's ``num_flow_steps`` (a finer integration of the same flow);
    ``integrator`` names the rule (slim_policy.flow.INTEGRATORS)."""
    if noise is None:
        noise = initial_noise(model, latent.shape[0], generator, latent.device, noise_scale)
    if cached:
        cache = model.build_cache(latent, proprio, lang, lang_mask)

        def velocity(x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
            return model.cached_velocity(cache, x, tau).float()
    else:
        def velocity(x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
            _, act_out = model("policy", latent, proprio, x, tau, lang, lang_mask)
            return model.velocity(act_out).float()
    return integrate(velocity, noise, flow_steps or model.cfg.num_flow_steps, integrator)


@torch.no_grad()
def encode_observation_views(model: SlimModel, views: torch.Tensor) -> torch.Tensor:
    """uint8 views (B, V, H, W, 3) -> Z_t (B, Nc, Dv), in the model's dtype."""
    dtype = next(model.parameters()).dtype
    return model.encode_views(preprocess(views, model.cfg.vision.image_size).to(dtype))


@torch.no_grad()
def predict_chunk(model: SlimModel, views: torch.Tensor, proprio: torch.Tensor, lang: torch.Tensor,
                  lang_mask: torch.Tensor, generator: torch.Generator | None = None,
                  noise_scale: float = 1.0, flow_steps: int | None = None,
                  integrator: str = "euler") -> torch.Tensor:
    """uint8 views (B, V, H, W, 3) -> normalised chunk (B, H, A): encoder + cached sampling."""
    dtype = next(model.parameters()).dtype
    latent = encode_observation_views(model, views)                                     # (B, Nc, Dv)
    return sample_actions(model, latent, proprio.to(dtype), lang.to(dtype), lang_mask, generator,
                          noise_scale=noise_scale, flow_steps=flow_steps, integrator=integrator)
