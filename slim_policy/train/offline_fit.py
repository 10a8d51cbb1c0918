"""Offline fit of a Stage-2 checkpoint: how well its sampled chunks match the demos, per action dimension.

``slim-policy fit CHECKPOINT --data DATA`` samples chunks (the policy's own cached sampler, the protocol's
Euler steps) for a fixed, seeded set of training windows and reports, per action dimension, the masked
MSE between sampled and demonstrated chunks divided by that dimension's variance over the same windows:
1.0 is what always predicting the mean would give, 0 is a perfect fit.

Two controls show what the policy reads. ``images shuffled`` gives each window the views of another
window of the same batch (proprio and instruction kept); ``proprio shuffled`` does the same to proprio.
A dimension whose error does not rise when the views are shuffled is not being read from the views; the
first cpu reference's x/y reach was such a dimension (issue 16).
"""
from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from slim_envs.spec import ACTION_LAYOUT, component_names
from slim_policy.checkpoint import load_checkpoint
from slim_policy.language import LanguageCache
from slim_policy.sampling import encode_observation_views, sample_actions
from slim_policy.train.data import Collate, build_dataset, language_encoder_for

CONTROLS = ("real", "images shuffled", "proprio shuffled")
ACTION_NAMES = tuple(component_names(ACTION_LAYOUT))   # ee_dpos.x ... ee_drot.z, gripper


def _permutation(n: int, seed: int) -> torch.Tensor:
    """A plain shuffle (a window may keep its own input): that only lowers the control's error, so the
    control errs on the side of "reads this input less", never more."""
    return torch.randperm(n, generator=torch.Generator().manual_seed(seed))


@torch.no_grad()
def offline_fit(checkpoint: str, data: str, windows: int = 512, batch: int = 64, seed: int = 123,
                language_path: str | None = None) -> dict:
    if windows < 2 or batch < 2:
        raise ValueError("windows and batch must both be >= 2 (the controls shuffle within a batch)")
    model, stats, directory = load_checkpoint(checkpoint)
    model.eval()
    cfg = model.cfg
    dataset = build_dataset(data, cfg, stage=2)
    language = LanguageCache(language_encoder_for(dataset, cfg, data, language_path), cfg.language.max_tokens)
    picks = np.random.default_rng(seed).integers(0, len(dataset), windows)
    collate = Collate(stats)
    sq = {name: torch.zeros(cfg.action_dim) for name in CONTROLS}
    actions, masks = [], []
    for start in range(0, windows, batch):
        c = collate([dataset[int(i)] for i in picks[start:start + batch]])
        n = len(c.instructions)
        lang, lang_mask = language.batch(c.instructions, torch.device("cpu"))
        mask = c.action_mask[..., None].float()                                          # (B, H, 1)
        perm = _permutation(n, seed + start)
        # The views are encoded once: shuffling encoded views equals encoding shuffled views (per-sample encoder).
        latent = encode_observation_views(model, c.images)                               # (B, Nc, Dv)
        inputs = {"real": (latent, c.proprio), "images shuffled": (latent[perm], c.proprio),
                  "proprio shuffled": (latent, c.proprio[perm])}
        for name, (views, proprio) in inputs.items():
            # The same sampling noise for every control, so only the shuffled input differs.
            pred = sample_actions(model, views, proprio, lang, lang_mask, torch.Generator().manual_seed(seed + start))
            sq[name] += (((pred - c.actions) ** 2) * mask).sum((0, 1))
        actions.append(c.actions * mask)
        masks.append(mask)
    a, m = torch.cat(actions), torch.cat(masks)
    count = m.sum((0, 1))                                                                # (A,)
    mean = a.sum((0, 1)) / count
    var = (((a - mean) ** 2) * m).sum((0, 1)) / count
    names = list(ACTION_NAMES) if len(ACTION_NAMES) == cfg.action_dim else [f"a{i}" for i in range(cfg.action_dim)]
    return {"checkpoint": str(directory), "data": data, "windows": windows, "seed": seed, "dimensions": names,
            "nmse": {name: (sq[name] / count / var.clamp_min(1e-12)).tolist() for name in CONTROLS}}


def format_fit(result: dict) -> str:
    names = result["dimensions"]
    lines = [f"offline fit of {result['checkpoint']} on {result['windows']} windows of {result['data']} "
             f"(seed {result['seed']}): sampled-chunk MSE / variance per dimension (1 = the mean's error)",
             f"{'':18}" + "".join(f"{n:>10}" for n in names)]
    for control, row in result["nmse"].items():
        lines.append(f"{control:18}" + "".join(f"{v:10.3f}" for v in row))
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", help="a Stage-2 checkpoint or run directory")
    p.add_argument("--data", required=True, help="demo directory/file or a pack (.npz)")
    p.add_argument("--windows", type=int, default=512, help="training windows to sample (default 512)")
    p.add_argument("--batch", type=int, default=64, help="windows per batch; the controls shuffle within one")
    p.add_argument("--seed", type=int, default=123, help="picks the windows and the sampling noise")
    p.add_argument("--language-path", default=None, help="local language-encoder weights, if not the default")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    result = offline_fit(args.checkpoint, args.data, args.windows, args.batch, args.seed, args.language_path)
    print(json.dumps(result, indent=2) if args.json else format_fit(result))
    return 0
