"""Training checkpoints: a policy checkpoint (slim_policy.checkpoint) plus the state to resume from.

    <run>/checkpoints/step_<N>/            N = optimiser steps done (8 digits)
        model.safetensors, config.json, norm_stats.json   the policy (loads with slim_policy.checkpoint)
        ema.safetensors                   Stage 1 only: the EMA target encoder (not part of the policy)
        optimizer.safetensors             AdamW moments and step counts, keyed ``state.<index>.<name>``
        rng.safetensors                   torch's CPU (and CUDA) RNG states
        train_state.json                  step, epoch, batch position in the epoch, optimiser groups (JSON)

Nothing here is pickled: tensors go to safetensors, scalars and group settings to JSON. A checkpoint is
written to ``<run>/.partial/`` and renamed into place, so a crash mid-write never leaves a directory that
looks complete; ``resolve_checkpoint`` then only ever sees whole checkpoints.
"""
from __future__ import annotations

import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from slim_policy.checkpoint import CHECKPOINTS_DIR, save_checkpoint
from slim_policy.ema import EmaEncoder
from slim_policy.model import SlimModel
from slim_policy.normalize import NormStats

STATE_FORMAT = "slim-train-state/1"
EMA, OPTIMIZER, RNG, STATE = "ema.safetensors", "optimizer.safetensors", "rng.safetensors", "train_state.json"
PARTIAL = ".partial"
_NAME = re.compile(r"^step_(\d+)$")


def checkpoint_name(step: int) -> str:
    return f"step_{step:08d}"


@dataclass
class Position:
    """Where training stands: ``step`` optimiser steps done; the next batch is batch ``batch`` of ``epoch``."""

    step: int = 0
    epoch: int = 0
    batch: int = 0


def _optimizer_payload(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], list[dict]]:
    sd = optimizer.state_dict()
    tensors = {f"state.{idx}.{key}": value.detach().contiguous().cpu()
               for idx, entry in sd["state"].items() for key, value in entry.items()}
    groups = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()} for g in sd["param_groups"]]
    return tensors, groups


def _restore_optimizer(optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor],
                       groups: list[dict]) -> None:
    current = optimizer.state_dict()["param_groups"]
    if [g["param_names"] for g in current] != [g["param_names"] for g in groups]:
        raise ValueError("the checkpoint's optimiser groups hold other parameters than this model's")
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        _, idx, name = key.split(".", 2)
        state.setdefault(int(idx), {})[name] = value
    for g in groups:
        g["betas"] = tuple(g["betas"])
    optimizer.load_state_dict({"state": state, "param_groups": groups})


def _rng_tensors() -> dict[str, torch.Tensor]:
    out = {"torch_cpu": torch.get_rng_state()}
    if torch.cuda.is_available():
        out.update({f"cuda.{i}": s for i, s in enumerate(torch.cuda.get_rng_state_all())})
    return out


def _restore_rng(tensors: dict[str, torch.Tensor]) -> None:
    torch.set_rng_state(tensors["torch_cpu"])
    cuda = [tensors[f"cuda.{i}"] for i in range(sum(k.startswith("cuda.") for k in tensors))]
    if cuda and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(cuda)


def save_training_checkpoint(run: Path, model: SlimModel, stats: NormStats, optimizer: torch.optim.Optimizer,
                             position: Position, ema: EmaEncoder | None, meta: dict[str, Any],
                             keep: int, keep_every: int | None = None) -> Path:
    """Write checkpoint ``step_<position.step>`` atomically, then drop all but the newest ``keep`` and,
    with ``keep_every`` N, those at multiples of N (a long run's learning curve keeps its points)."""
    name = checkpoint_name(position.step)
    partial = run / PARTIAL / name
    shutil.rmtree(partial, ignore_errors=True)
    save_checkpoint(partial, model, stats, meta={**meta, "step": position.step})
    if ema is not None:
        save_file({k: v.detach().contiguous().cpu() for k, v in ema.encoder.state_dict().items()},
                  str(partial / EMA))
    opt_tensors, groups = _optimizer_payload(optimizer)
    save_file(opt_tensors, str(partial / OPTIMIZER))
    save_file(_rng_tensors(), str(partial / RNG))
    payload = {"format": STATE_FORMAT, "step": position.step, "epoch": position.epoch, "batch": position.batch,
               "ema_momentum": ema.momentum if ema is not None else None, "optimizer_groups": groups}
    (partial / STATE).write_text(json.dumps(payload, indent=1) + "\n")
    final = run / CHECKPOINTS_DIR / name
    final.parent.mkdir(parents=True, exist_ok=True)
    if final.exists():
        shutil.rmtree(final)
    os.replace(partial, final)
    _prune(run / CHECKPOINTS_DIR, keep, keep_every)
    return final


def _prune(directory: Path, keep: int, keep_every: int | None = None) -> None:
    steps = sorted((int(m.group(1)), p) for p in directory.iterdir() if (m := _NAME.match(p.name)) and p.is_dir())
    for step, path in steps[:-keep] if keep > 0 else []:
        if keep_every and step % keep_every == 0:
            continue
        shutil.rmtree(path)


def latest_training_checkpoint(run: Path) -> Path | None:
    """The newest ``step_<N>`` under ``<run>/checkpoints`` that holds a training state, or None."""
    directory = run / CHECKPOINTS_DIR
    if not directory.is_dir():
        return None
    found = [(int(m.group(1)), p) for p in directory.iterdir()
             if (m := _NAME.match(p.name)) and (p / STATE).is_file()]
    return max(found)[1] if found else None


def load_training_state(directory: Path, model: SlimModel, optimizer: torch.optim.Optimizer,
                        ema: EmaEncoder | None) -> Position:
    """Restore weights, optimiser, EMA encoder and RNG from ``directory`` (in place); returns the position."""
    payload = json.loads((directory / STATE).read_text())
    if payload.get("format") != STATE_FORMAT:
        raise ValueError(f"{directory / STATE}: format {payload.get('format')!r}, expected {STATE_FORMAT!r}")
    device = next(model.parameters()).device
    model.load_state_dict(load_file(str(directory / "model.safetensors"), device=str(device)), strict=True)
    if ema is not None:
        if not (directory / EMA).is_file():
            raise FileNotFoundError(f"{directory} has no {EMA}, but this Stage-1 run uses an EMA target")
        ema.encoder.load_state_dict(load_file(str(directory / EMA), device=str(device)), strict=True)
    # On CPU: load_state_dict moves moments to their parameter's device and keeps step counts on the CPU,
    # where AdamW (capturable=False) requires them.
    _restore_optimizer(optimizer, load_file(str(directory / OPTIMIZER)), payload["optimizer_groups"])
    _restore_rng(load_file(str(directory / RNG)))
    return Position(step=payload["step"], epoch=payload["epoch"], batch=payload["batch"])
