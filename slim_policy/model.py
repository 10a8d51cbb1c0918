"""The SLIM model: visual encoder, stream interfaces, the MoT trunk and the two heads.

Observation stream (No = 1 + Nc + Nz tokens):
    [ state token q_t | Z_t: Nc dense patch tokens of both views | Nz future slots ]
    future slots hold the projected clean Z_{t+H} in the IDM branch and the learned M_z otherwise.
Action stream (Na = R + H tokens):
    [ R learned registers | H action tokens from the action encoder ]
Both streams get learned position embeddings. The observation stream is modulated (AdaLN) by the
objective's learned condition embedding; the action stream by an MLP of the flow-time embedding plus it.
Heads: velocity (action tokens -> R^A), future latent (future-slot tokens -> the encoder's width).
The time convention lives in slim_policy.flow.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from slim_policy.config import OBJECTIVES, SlimConfig, ViTConfig
from slim_policy.trunk import ObsCache, Trunk
from slim_policy.encoders import build_vision_encoder
from slim_policy.vision_weights import load_vision_weights

MAX_PERIOD = 10000.0   # longest sinusoid period of the time embedding (the transformer convention)
INIT_STD = 0.02


def sinusoid(tau: torch.Tensor, dim: int, scale: float) -> torch.Tensor:
    """tau (B,) -> (B, dim) [sin | cos] features of tau * scale over geometric frequencies."""
    half = dim // 2
    freqs = torch.exp(-math.log(MAX_PERIOD) * torch.arange(half, device=tau.device, dtype=torch.float32) / half)
    args = tau.float()[:, None] * scale * freqs[None]                                   # (B, dim/2)
    return torch.cat([torch.sin(args), torch.cos(args)], dim=-1)                        # (B, dim)


class MLP(nn.Module):
    def __init__(self, d_in: int, hidden: int, d_out: int):
        super().__init__()
        self.fc1 = nn.Linear(d_in, hidden)
        self.fc2 = nn.Linear(hidden, d_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class ActionEncoder(nn.Module):
    """3-layer MLP: linear to d, concatenate the flow-time embedding, mix back to d, project."""

    def __init__(self, action_dim: int, width: int):
        super().__init__()
        self.inp = nn.Linear(action_dim, width)
        self.mix = nn.Linear(2 * width, width)
        self.out = nn.Linear(width, width)

    def forward(self, actions: torch.Tensor, tau_emb: torch.Tensor) -> torch.Tensor:
        a = self.inp(actions)                                                           # (B, H, D)
        t = tau_emb[:, None].expand(-1, a.shape[1], -1).to(a.dtype)                     # (B, H, D)
        return self.out(F.silu(self.mix(torch.cat([a, t], dim=-1))))                    # (B, H, D)


class SlimModel(nn.Module):
    """Built on the `meta` device it holds no memory (parameter counts, shape checks); `build_model`
    materialises it. Elsewhere it initialises from `generator` (default: seed 0), never the global RNG."""

    def __init__(self, cfg: SlimConfig, generator: torch.Generator | None = None):
        super().__init__()
        self.cfg = cfg
        d, dv = cfg.trunk.width, cfg.vision.width
        self.vision = build_vision_encoder(cfg.vision)    # the seam: ViT or conv, by cfg.vision.kind
        # -- observation-stream interface --
        self.obs_proj = nn.Linear(dv, d)                    # shared by Z_t and (IDM) Z_{t+H}
        self.proprio_proj = nn.Linear(cfg.proprio_dim, d)
        self.future_slots = nn.Parameter(torch.zeros(cfg.num_future_slots, d))   # M_z
        self.obs_pos = nn.Parameter(torch.zeros(cfg.max_obs_positions, d))
        # -- action-stream interface --
        self.action_encoder = ActionEncoder(cfg.action_dim, d)
        self.registers = nn.Parameter(torch.zeros(cfg.num_action_registers, d))
        self.act_pos = nn.Parameter(torch.zeros(cfg.max_action_positions, d))
        # -- conditioning --
        self.lang_proj = nn.Linear(cfg.language.dim, d)
        self.lang_pos = nn.Parameter(torch.zeros(cfg.language.max_tokens, d))
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.objective_embed = nn.Embedding(len(OBJECTIVES), d)
        # -- trunk and heads --
        self.trunk = Trunk(cfg.trunk)
        self.velocity_head = MLP(d, cfg.head_hidden, cfg.action_dim)
        self.future_head = MLP(d, cfg.head_hidden, dv)
        device = self.obs_pos.device
        if device.type != "meta":
            self.init_weights(generator or torch.Generator(device=device).manual_seed(0))

    @torch.no_grad()
    def init_weights(self, generator: torch.Generator) -> None:
        """Random init of everything (re-runnable, so a model built on `meta` can be materialised)."""
        self.vision.init_weights(generator)
        for name, m in self.named_modules():
            if name.startswith("vision"):
                continue
            if isinstance(m, nn.Linear):
                nn.init.trunc_normal_(m.weight, std=INIT_STD, generator=generator)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        for p in (self.future_slots, self.obs_pos, self.registers, self.act_pos, self.lang_pos,
                  self.objective_embed.weight):
            nn.init.normal_(p, std=INIT_STD, generator=generator)
        # AdaLN starts as identity (scale = shift = 0), so early training sees plain pre-norm blocks.
        for block in self.trunk.blocks:
            for stream in (block.obs, block.act):
                nn.init.zeros_(stream.modulation.weight)
                nn.init.zeros_(stream.modulation.bias)

    # ---- tokens ---------------------------------------------------------------------------------------
    def encode_views(self, images: torch.Tensor) -> torch.Tensor:
        """Preprocessed views (B, V, 3, S, S) -> Z (B, V*P, Dv), all views' patch tokens in one sequence."""
        return self.vision(images).flatten(1, 2)                                        # (B, Nc, Dv)

    def obs_tokens(self, latent: torch.Tensor, proprio: torch.Tensor, future: torch.Tensor | None) -> torch.Tensor:
        b = latent.shape[0]
        state = self.proprio_proj(proprio.to(latent.dtype))[:, None]                    # (B, 1, D)
        current = self.obs_proj(latent)                                                 # (B, Nc, D)
        slots = (self.obs_proj(future) if future is not None
                 else self.future_slots[None].expand(b, -1, -1))                        # (B, Nz, D)
        tokens = torch.cat([state, current, slots.to(current.dtype)], dim=1)            # (B, No, D)
        return tokens + self.obs_pos[: tokens.shape[1]]

    def action_tokens(self, actions: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        emb = sinusoid(tau, self.cfg.trunk.width, self.cfg.time_embed_scale)            # (B, D)
        # The sampler keeps the chunk in float32 across Euler steps; the trunk runs in the model's dtype.
        acts = self.action_encoder(actions.to(self.action_encoder.inp.weight.dtype), emb)   # (B, H, D)
        regs = self.registers[None].expand(acts.shape[0], -1, -1).to(acts.dtype)        # (B, R, D)
        tokens = torch.cat([regs, acts], dim=1)                                         # (B, Na, D)
        return tokens + self.act_pos[: tokens.shape[1]]

    def lang_tokens(self, lang: torch.Tensor) -> torch.Tensor:
        """Frozen encoder embeddings (B, L, Dl) -> cross-attention context (B, L, D)."""
        if lang.shape[-1] != self.cfg.language.dim or lang.shape[1] > self.cfg.language.max_tokens:
            raise ValueError(f"language embeddings {tuple(lang.shape)} do not fit (B, <= "
                             f"{self.cfg.language.max_tokens}, {self.cfg.language.dim})")
        x = self.lang_proj(lang.to(self.lang_proj.weight.dtype))                        # (B, L, D)
        return x + self.lang_pos[: x.shape[1]]

    def conditions(self, objective: str, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """AdaLN condition vectors (B, D): observation stream, action stream."""
        ids = torch.full_like(tau, OBJECTIVES.index(objective), dtype=torch.long)       # (B,)
        task = self.objective_embed(ids)                                                # (B, D)
        time = self.time_mlp(sinusoid(tau, self.cfg.trunk.width, self.cfg.time_embed_scale).to(task.dtype))
        return task, time + task

    def blocked_obs_rows(self, objective: str) -> int:
        if objective not in OBJECTIVES:
            raise ValueError(f"unknown objective {objective!r}; valid: {OBJECTIVES}")
        if objective == "fdm":
            return 1 + self.cfg.num_current_tokens      # state + Z_t; the future slots read the actions
        return self.cfg.obs_len                          # policy, IDM: no observation row sees an action

    # ---- forward passes -------------------------------------------------------------------------------
    def forward(self, objective: str, latent: torch.Tensor, proprio: torch.Tensor, actions: torch.Tensor,
                tau: torch.Tensor, lang: torch.Tensor, lang_mask: torch.Tensor,
                future: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Joint pass of both streams -> final-normed (obs (B, No, D), act (B, Na, D))."""
        blocked = self.blocked_obs_rows(objective)
        if (future is not None) != (objective == "idm"):
            raise ValueError("the future latent fills the future slots in the IDM branch only")
        obs_cond, act_cond = self.conditions(objective, tau)
        return self.trunk(self.obs_tokens(latent, proprio, future), self.action_tokens(actions, tau),
                          obs_cond, act_cond, self.lang_tokens(lang), lang_mask, blocked)

    def velocity(self, act_out: torch.Tensor) -> torch.Tensor:
        return self.velocity_head(act_out[:, self.cfg.num_action_registers:])           # (B, H, A)

    def future_prediction(self, obs_out: torch.Tensor) -> torch.Tensor:
        return self.future_head(obs_out[:, -self.cfg.num_future_slots:])                # (B, Nz, Dv)

    # ---- policy inference with the observation side cached -------------------------------------------
    def build_cache(self, latent: torch.Tensor, proprio: torch.Tensor, lang: torch.Tensor,
                    lang_mask: torch.Tensor) -> ObsCache:
        tau = torch.zeros(latent.shape[0], device=latent.device)                        # unused by obs side
        obs_cond, _ = self.conditions("policy", tau)
        return self.trunk.build_cache(self.obs_tokens(latent, proprio, None), obs_cond,
                                      self.lang_tokens(lang), lang_mask)

    def cached_velocity(self, cache: ObsCache, x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        _, act_cond = self.conditions("policy", tau)
        return self.velocity(self.trunk.act_forward(self.action_tokens(x, tau), act_cond, cache))


def build_model(cfg: SlimConfig, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32,
                seed: int = 0, vision_weights: str | None = None) -> SlimModel:
    """Allocate the parameters once, directly in `dtype` on `device`, initialise them from `seed`, and
    optionally load a real DINOv2 checkpoint into the visual encoder."""
    if vision_weights is not None and not isinstance(cfg.vision.encoder, ViTConfig):
        raise ValueError(f"vision weights are DINOv2 ViT state dicts; preset {cfg.name!r} has a "
                         f"{cfg.vision.kind!r} encoder")
    with torch.device("meta"):
        model = SlimModel(cfg)
    model = model.to(dtype=dtype).to_empty(device=device)
    model.init_weights(torch.Generator(device=device).manual_seed(seed))
    if vision_weights is not None:
        load_vision_weights(model.vision, vision_weights)
    return model
