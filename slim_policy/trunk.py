"""The Mixture-of-Transformers interaction trunk.

Two streams (observation: state token, Z_t, future slots; action: registers, action tokens) keep their own
parameters: AdaLN-modulated norms, Q/K/V, output projection, language cross-attention and GELU feed-forward.
They meet in ONE joint attention per block over the concatenated tokens, under an objective-specific mask:
the first ``blocked_obs_rows`` observation rows may not attend to action columns (every observation row in
the policy and IDM branches; the state and current rows in the FDM branch, so future slots read the clean
actions). Action rows attend to everything. Language enters only through cross-attention.

When every observation row is blocked (policy), the observation stream does not depend on the actions, so
``build_cache`` runs it once and keeps each block's observation K/V and the action stream's language K/V;
``act_forward`` then runs only the action stream per flow step. It computes the same function as
``forward`` with the policy mask.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from slim_policy.config import TrunkConfig

ADALN_CHUNKS = 4   # (shift, scale) before attention and (shift, scale) before the feed-forward


def split_heads(x: torch.Tensor, heads: int) -> torch.Tensor:
    b, n, d = x.shape
    return x.view(b, n, heads, d // heads).transpose(1, 2)                              # (B, h, N, dh)


def merge_heads(x: torch.Tensor) -> torch.Tensor:
    b, h, n, dh = x.shape
    return x.transpose(1, 2).reshape(b, n, h * dh)                                      # (B, N, D)


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]                                    # (B, N, D)


def joint_mask(n_obs: int, n_act: int, blocked_obs_rows: int, device: torch.device) -> torch.Tensor:
    """(No+Na, No+Na) bool, True = may attend: the first blocked_obs_rows rows lose the action columns."""
    allowed = torch.ones(n_obs + n_act, n_obs + n_act, dtype=torch.bool, device=device)
    allowed[:blocked_obs_rows, n_obs:] = False
    return allowed


@dataclass
class LayerCache:
    obs_k: torch.Tensor      # (B, h, No, dh) observation keys of the joint attention
    obs_v: torch.Tensor      # (B, h, No, dh)
    lang_k: torch.Tensor     # (B, h, L, dh) action-stream cross-attention keys
    lang_v: torch.Tensor     # (B, h, L, dh)


@dataclass
class ObsCache:
    layers: list[LayerCache]
    lang_mask: torch.Tensor  # (B, L) bool, True = real token


class CrossAttention(nn.Module):
    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(width, width)
        self.k = nn.Linear(width, width)
        self.v = nn.Linear(width, width)
        self.out = nn.Linear(width, width)

    def kv(self, lang: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return split_heads(self.k(lang), self.heads), split_heads(self.v(lang), self.heads)  # (B, h, L, dh)

    def forward(self, x: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor], lang_mask: torch.Tensor) -> torch.Tensor:
        q = split_heads(self.q(x), self.heads)                                          # (B, h, N, dh)
        out = F.scaled_dot_product_attention(q, kv[0], kv[1], attn_mask=lang_mask[:, None, None, :])
        return self.out(merge_heads(out))                                               # (B, N, D)


class Stream(nn.Module):
    """One stream's share of a block; the block owns the attention that joins the two streams."""

    def __init__(self, cfg: TrunkConfig):
        super().__init__()
        d = cfg.width
        self.heads, self.eps = cfg.heads, cfg.norm_eps
        self.modulation = nn.Linear(d, ADALN_CHUNKS * d)    # AdaLN from the stream's condition vector
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)
        self.norm_cross = nn.LayerNorm(d, eps=cfg.norm_eps)  # plain LN: language needs no modulation
        self.cross = CrossAttention(d, cfg.heads)
        hidden = int(d * cfg.ffn_mult)
        self.ffn = nn.Sequential(nn.Linear(d, hidden), nn.GELU(), nn.Linear(hidden, d))

    def mods(self, cond: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return self.modulation(F.silu(cond)).chunk(ADALN_CHUNKS, dim=-1)               # 4 x (B, D)

    def _norm(self, x: torch.Tensor) -> torch.Tensor:
        return F.layer_norm(x, (x.shape[-1],), eps=self.eps)

    def qkv_heads(self, x: torch.Tensor, mods: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
        h = modulate(self._norm(x), mods[0], mods[1])                                   # (B, N, D)
        return tuple(split_heads(t, self.heads) for t in self.qkv(h).chunk(3, dim=-1))  # 3 x (B, h, N, dh)

    def finish(self, x: torch.Tensor, attn: torch.Tensor, mods: tuple[torch.Tensor, ...],
               lang_kv: tuple[torch.Tensor, torch.Tensor], lang_mask: torch.Tensor) -> torch.Tensor:
        """Residual after the joint attention, then language cross-attention, then the feed-forward."""
        x = x + self.proj(merge_heads(attn))                                            # (B, N, D)
        x = x + self.cross(self.norm_cross(x), lang_kv, lang_mask)
        return x + self.ffn(modulate(self._norm(x), mods[2], mods[3]))


class MoTBlock(nn.Module):
    def __init__(self, cfg: TrunkConfig):
        super().__init__()
        self.obs = Stream(cfg)
        self.act = Stream(cfg)

    def forward(self, obs: torch.Tensor, act: torch.Tensor, obs_cond: torch.Tensor, act_cond: torch.Tensor,
                lang: torch.Tensor, lang_mask: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mo, ma = self.obs.mods(obs_cond), self.act.mods(act_cond)
        qo, ko, vo = self.obs.qkv_heads(obs, mo)                                        # (B, h, No, dh)
        qa, ka, va = self.act.qkv_heads(act, ma)                                        # (B, h, Na, dh)
        out = F.scaled_dot_product_attention(torch.cat([qo, qa], 2), torch.cat([ko, ka], 2),
                                             torch.cat([vo, va], 2), attn_mask=mask)   # (B, h, No+Na, dh)
        n_obs = obs.shape[1]
        obs = self.obs.finish(obs, out[:, :, :n_obs], mo, self.obs.cross.kv(lang), lang_mask)
        act = self.act.finish(act, out[:, :, n_obs:], ma, self.act.cross.kv(lang), lang_mask)
        return obs, act

    def obs_forward(self, obs: torch.Tensor, obs_cond: torch.Tensor, lang: torch.Tensor,
                    lang_mask: torch.Tensor) -> tuple[torch.Tensor, LayerCache]:
        """Observation stream alone; equals ``forward`` for obs rows when they are all blocked from actions."""
        mo = self.obs.mods(obs_cond)
        qo, ko, vo = self.obs.qkv_heads(obs, mo)                                        # (B, h, No, dh)
        out = F.scaled_dot_product_attention(qo, ko, vo)                                # (B, h, No, dh)
        obs = self.obs.finish(obs, out, mo, self.obs.cross.kv(lang), lang_mask)
        lang_k, lang_v = self.act.cross.kv(lang)
        return obs, LayerCache(ko, vo, lang_k, lang_v)

    def act_forward(self, act: torch.Tensor, act_cond: torch.Tensor, cache: LayerCache,
                    lang_mask: torch.Tensor) -> torch.Tensor:
        ma = self.act.mods(act_cond)
        qa, ka, va = self.act.qkv_heads(act, ma)                                        # (B, h, Na, dh)
        out = F.scaled_dot_product_attention(qa, torch.cat([cache.obs_k, ka], 2),
                                             torch.cat([cache.obs_v, va], 2))           # (B, h, Na, dh)
        return self.act.finish(act, out, ma, (cache.lang_k, cache.lang_v), lang_mask)


class Trunk(nn.Module):
    def __init__(self, cfg: TrunkConfig):
        super().__init__()
        self.blocks = nn.ModuleList(MoTBlock(cfg) for _ in range(cfg.depth))
        self.obs_norm = nn.LayerNorm(cfg.width, eps=cfg.norm_eps)
        self.act_norm = nn.LayerNorm(cfg.width, eps=cfg.norm_eps)

    def forward(self, obs: torch.Tensor, act: torch.Tensor, obs_cond: torch.Tensor, act_cond: torch.Tensor,
                lang: torch.Tensor, lang_mask: torch.Tensor, blocked_obs_rows: int) -> tuple[torch.Tensor, torch.Tensor]:
        mask = joint_mask(obs.shape[1], act.shape[1], blocked_obs_rows, obs.device)    # (No+Na, No+Na)
        for block in self.blocks:
            obs, act = block(obs, act, obs_cond, act_cond, lang, lang_mask, mask)
        return self.obs_norm(obs), self.act_norm(act)                                   # (B,No,D), (B,Na,D)

    def build_cache(self, obs: torch.Tensor, obs_cond: torch.Tensor, lang: torch.Tensor,
                    lang_mask: torch.Tensor) -> ObsCache:
        layers = []
        for block in self.blocks:
            obs, layer = block.obs_forward(obs, obs_cond, lang, lang_mask)
            layers.append(layer)
        return ObsCache(layers, lang_mask)

    def act_forward(self, act: torch.Tensor, act_cond: torch.Tensor, cache: ObsCache) -> torch.Tensor:
        for block, layer in zip(self.blocks, cache.layers):
            act = block.act_forward(act, act_cond, layer, cache.lang_mask)
        return self.act_norm(act)                                                       # (B, Na, D)
