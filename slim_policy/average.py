"""`slim-policy average`: one checkpoint whose weights are the mean of several (stochastic weight averaging).

Checkpoints saved along one run (or fine-tuned from one another) sit in one basin of the loss; their mean
is often a better policy than any one of them, the way an EMA of weights is. Every input must have the
same model (its config, up to the inference-only fields), the same normalisation stats and the same
tensors; the output takes the first input's config and stats and records what it was averaged from.
Floating-point tensors are averaged in float64 and stored in their own dtype; any other tensor must be
equal in every input.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import torch
from safetensors.torch import load_file

from slim_policy.checkpoint import WEIGHTS, load_checkpoint, read_config, read_stats, resolve_checkpoint, \
    save_checkpoint, weights_sha256
from slim_policy.config import same_weights_config


def average_checkpoints(specs: Sequence[str | Path], out: str | Path) -> Path:
    if len(specs) < 2:
        raise ValueError("average needs at least two checkpoints")
    dirs = [resolve_checkpoint(s) for s in specs]
    if len(set(d.resolve() for d in dirs)) != len(dirs):
        raise ValueError("the same checkpoint is named twice")
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} exists and is not empty; averaging never overwrites a checkpoint")
    model, stats, _ = load_checkpoint(dirs[0])
    for d in dirs[1:]:
        if not same_weights_config(read_config(d), model.cfg):
            raise ValueError(f"{d} has another model config than {dirs[0]}")
        if read_stats(d).to_dict() != stats.to_dict():
            raise ValueError(f"{d} has other normalisation stats than {dirs[0]}: its actions are not "
                             f"the same units, so its weights cannot be averaged with them")
    reference = model.state_dict()
    sums = {k: v.double() for k, v in reference.items() if v.is_floating_point()}
    for d in dirs[1:]:
        state = load_file(str(d / WEIGHTS))
        if set(state) != set(reference) or any(state[k].shape != reference[k].shape for k in reference):
            raise ValueError(f"{d / WEIGHTS} does not hold the same tensors as {dirs[0] / WEIGHTS}")
        for k, v in state.items():
            if k in sums:
                sums[k] += v.double()
            elif not torch.equal(v, reference[k]):
                raise ValueError(f"non-float tensor {k} differs between {dirs[0]} and {d}")
    mean = {k: (sums[k] / len(dirs)).to(reference[k].dtype) if k in sums else reference[k] for k in reference}
    model.load_state_dict(mean, strict=True)
    meta = {"averaged_from": [{"checkpoint": str(d), "weights_sha256": weights_sha256(d)} for d in dirs]}
    return save_checkpoint(out, model, stats, meta)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoints", nargs="+", help="checkpoint directories (or their model.safetensors)")
    p.add_argument("--out", required=True, help="new checkpoint directory (must not exist or be empty)")


def run(args: argparse.Namespace) -> int:
    out = average_checkpoints(args.checkpoints, args.out)
    print(f"averaged {len(args.checkpoints)} checkpoints into {out}")
    return 0
