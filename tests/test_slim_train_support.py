"""Shared helpers of the SLIM training tests (no tests here): a small real demonstration set, generated
once per session with `slim-envs demos` (2 expert demos of carrot_in_bowl at 64 px, ~300 windows), and
training options for the tiny preset at 32 px with the hash language encoder (no model weights needed).

The demos are cached in this module, not in a fixture: a fixture imported into several test modules
would run once per module.
"""
from __future__ import annotations

import atexit
import contextlib
import io
import shutil
import tempfile
from pathlib import Path

from slim_policy.config import SlimConfig
from slim_policy.train.options import TrainOptions, resolve_configs

TASK = "carrot_in_bowl"
# 32 px views (4 x 4 patches of 8 px per view): the smallest the tiny ViT handles with a real patch grid.
OVERRIDES = ("language.encoder=hash", "vision.image_size=32",
             "train.stage1.warmup_steps=2", "train.stage2.warmup_steps=2")
_CACHE: dict[str, Path] = {}


def demo_dir() -> Path:
    if "demos" not in _CACHE:
        from slim_envs.cli import main

        base = Path(tempfile.mkdtemp(prefix="slim-train-demos-"))
        atexit.register(shutil.rmtree, base, ignore_errors=True)
        out = base / "demos"
        with contextlib.redirect_stdout(io.StringIO()):
            code = main(["demos", "--tasks", TASK, "--per-task", "2", "--image-size", "64", "--out", str(out),
                         "--quiet"])
        assert code == 0, "slim-envs demos failed"
        _CACHE["demos"] = out
    return _CACHE["demos"]


def options(out: Path, stage: int = 1, steps: int = 6, batch_size: int = 4, extra: tuple[str, ...] = (),
            plots: bool = False, seed: int = 0, **changes) -> TrainOptions:
    """Figures are off by default: drawing them costs more than these few training steps."""
    return TrainOptions(stage=stage, config="tiny", data=str(demo_dir()), out=str(out), steps=steps,
                        batch_size=batch_size, seed=seed, overrides=OVERRIDES + extra, plots=plots, **changes)


def resolved_model_config(opts: TrainOptions) -> SlimConfig:
    return resolve_configs(opts)[0]
