"""Stage-1 collapse diagnostics on future latents (the paper's EMA-vs-no-EMA table).

All statistics pool the tokens of a batch: latents (B, N, D) -> X (B*N, D), uncentred (a collapse to one
shared vector must show up as a rank-1 spectrum, which centring would hide).
  effective_rank     exp(entropy of the normalised singular values), Roy & Vetterli (2007); 1 .. D
  top1/top5_energy   share of sum(s^2) in the largest 1 / 5 singular values
  token_cosine       mean cosine similarity over all pairs of distinct tokens
  future_mse         MSE between the feature-LayerNormed FDM prediction and target (the loss's normalisation);
                     a LOW value next to a low rank means the target collapsed, not that prediction improved
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

TOP_K = 5


@torch.no_grad()
def spectrum_stats(latents: torch.Tensor) -> dict[str, float]:
    x = latents.detach().float().reshape(-1, latents.shape[-1])                        # (T, D)
    s = torch.linalg.svdvals(x)                                                         # (min(T, D),)
    p = s / s.sum().clamp_min(1e-12)
    entropy = -(p * p.clamp_min(1e-12).log()).sum()
    energy = s.pow(2)
    total = energy.sum().clamp_min(1e-12)
    return {"effective_rank": entropy.exp().item(), "top1_energy": (energy[:1].sum() / total).item(),
            "top5_energy": (energy[:TOP_K].sum() / total).item()}


@torch.no_grad()
def mean_token_cosine(latents: torch.Tensor) -> float:
    """Mean off-diagonal cosine similarity, in O(T D): sum_{i != j} <u_i, u_j> = |sum u|^2 - T."""
    u = F.normalize(latents.detach().float().reshape(-1, latents.shape[-1]), dim=-1)    # (T, D)
    t = u.shape[0]
    if t < 2:
        return float("nan")
    return ((u.sum(0).pow(2).sum() - t) / (t * (t - 1))).item()


@torch.no_grad()
def future_mse(prediction: torch.Tensor, target: torch.Tensor) -> float:
    d = prediction.shape[-1]
    return F.mse_loss(F.layer_norm(prediction.float(), (d,)), F.layer_norm(target.float(), (d,))).item()


def collapse_diagnostics(future: torch.Tensor, prediction: torch.Tensor, target: torch.Tensor) -> dict[str, float]:
    """future: the online encoder's Z_{t+H} (B, Nz, Dv); prediction/target: the FDM head's output and target."""
    return {**spectrum_stats(future), "token_cosine": mean_token_cosine(future),
            "future_mse": future_mse(prediction, target)}
