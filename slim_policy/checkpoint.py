"""Policy checkpoints: a directory of plain files; loading never unpickles.

    <dir>/model.safetensors   the SlimModel state dict (the EMA target encoder is not part of it)
    <dir>/config.json         {"format": FORMAT, "config": <SlimConfig as a dict>, "meta": {...}}
    <dir>/norm_stats.json     NormStats: action (and optional proprio) percentile ranges

A run directory points at its newest checkpoint: ``<run>/checkpoints/<name>/`` holding the files above,
newest = largest step number in the name (``step_000500`` > ``step_000200``).
"""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from slim_policy.config import SlimConfig, config_from_dict, config_to_dict
from slim_policy.model import SlimModel
from slim_policy.normalize import NormStats

FORMAT = "slim-policy-checkpoint/1"
WEIGHTS, CONFIG, STATS = "model.safetensors", "config.json", "norm_stats.json"
CHECKPOINTS_DIR = "checkpoints"
_STEP = re.compile(r"(\d+)")


def save_checkpoint(directory: str | Path, model: SlimModel, stats: NormStats,
                    meta: dict[str, Any] | None = None) -> Path:
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    save_file(tensors, str(directory / WEIGHTS), metadata={"format": FORMAT})
    payload = {"format": FORMAT, "config": config_to_dict(model.cfg), "meta": meta or {}}
    (directory / CONFIG).write_text(json.dumps(payload, indent=2) + "\n")
    (directory / STATS).write_text(json.dumps(stats.to_dict(), indent=2) + "\n")
    return directory


def weights_sha256(directory: str | Path) -> str | None:
    """sha256 of a checkpoint's model.safetensors (what a results file or an average is traced back to)."""
    path = Path(directory) / WEIGHTS
    if not path.is_file():
        return None
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _step_of(path: Path) -> int:
    numbers = _STEP.findall(path.name)
    return int(numbers[-1]) if numbers else -1


def resolve_checkpoint(spec: str | Path) -> Path:
    """A checkpoint directory, its model.safetensors, or a run directory -> the checkpoint directory."""
    path = Path(spec).expanduser()
    if path.is_file() and path.name == WEIGHTS:
        path = path.parent
    if not path.exists():
        raise FileNotFoundError(f"SLIM checkpoint not found: {spec}")
    if (path / WEIGHTS).is_file():
        return path
    candidates = [p for p in (path / CHECKPOINTS_DIR).glob("*") if (p / WEIGHTS).is_file()]
    if not candidates:
        raise FileNotFoundError(f"{spec} is neither a checkpoint directory (no {WEIGHTS}) nor a run "
                                f"directory with {CHECKPOINTS_DIR}/<name>/{WEIGHTS}")
    return max(candidates, key=lambda p: (_step_of(p), p.name))


def read_config(directory: Path) -> SlimConfig:
    path = directory / CONFIG
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {directory} has no {CONFIG}")
    payload = json.loads(path.read_text())
    if payload.get("format") != FORMAT:
        raise ValueError(f"{path}: format {payload.get('format')!r}, expected {FORMAT!r}")
    return config_from_dict(payload["config"])


def read_stats(directory: Path) -> NormStats:
    path = directory / STATS
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {directory} has no {STATS}")
    return NormStats.from_dict(json.loads(path.read_text()))


def load_checkpoint(spec: str | Path, device: str | torch.device = "cpu",
                    dtype: torch.dtype = torch.float32) -> tuple[SlimModel, NormStats, Path]:
    """Build the model from config.json on `meta`, then materialise it from the safetensors weights."""
    directory = resolve_checkpoint(spec)
    cfg, stats = read_config(directory), read_stats(directory)
    with torch.device("meta"):
        model = SlimModel(cfg)
    state = load_file(str(directory / WEIGHTS), device=str(device))
    missing = sorted(set(model.state_dict()) - set(state))
    unexpected = sorted(set(state) - set(model.state_dict()))
    if missing or unexpected:
        raise ValueError(f"{directory / WEIGHTS} does not match its config: missing {missing[:8]}, "
                         f"unexpected {unexpected[:8]}")
    model.load_state_dict(state, strict=True, assign=True)
    return model.to(device=device, dtype=dtype).eval(), stats, directory
