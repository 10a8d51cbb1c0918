"""Arguments of `slim-policy train` and their translation into TrainOptions.

Single process: ``slim-policy train --stage 1 --config tiny --data demos/ --out runs/s1``.
Data parallel: ``torchrun --nproc_per_node 2 -m slim_policy.cli train ...`` (same arguments; --batch-size is
the global batch). Stage 2 from Stage 1: ``--stage 2 --init runs/s1`` (a run dir means its newest
checkpoint); Stage 2 without --init is the Stage-2-only ablation, recorded in run.json.
"""
from __future__ import annotations

import argparse
import json

import torch

from slim_policy.config import preset_names
from slim_policy.train.options import TrainOptions


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stage", type=int, choices=(1, 2), required=True)
    p.add_argument("--config", required=True, help=f"preset (model and training): {', '.join(preset_names())}")
    p.add_argument("--data", required=True, help="directory of demonstration HDF5 files (`slim-envs demos --out`)")
    p.add_argument("--out", required=True, help="run directory (re-running the same command resumes it)")
    p.add_argument("--init", default=None, help="checkpoint or run directory to start from (Stage 2: Stage 1's run)")
    length = p.add_mutually_exclusive_group()
    length.add_argument("--steps", type=int, default=None, help="total optimiser steps")
    length.add_argument("--epochs", type=float, default=None, help="passes over the windows (default: the preset's)")
    p.add_argument("--batch-size", type=int, default=None, help="GLOBAL batch size (default: the preset's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=0, help="DataLoader worker processes (do not change results)")
    p.add_argument("--frame-cache", action=argparse.BooleanOptionalAction, default=None,
                   help="decode and resize every view once and keep it in RAM at the model's image size (the "
                        "750 benchmark demos: ~3.7 GB at 64 px, ~5.8 GB at 80 px); best with --workers 0 (each "
                        "worker keeps its own). Default: the preset's (on for cpu, off for tiny and paper)"),
    p.add_argument("--vision-weights", default=None, metavar="FILE",
                   help="start the ViT encoder from a DINOv2 checkpoint: the official facebookresearch state dict "
                        "(torch.hub dinov2_vitb14, keys cls_token, pos_embed, mask_token, patch_embed.proj.*, "
                        "blocks.N.{norm1,attn.qkv,attn.proj,ls1.gamma,norm2,mlp.fc1,mlp.fc2,ls2.gamma}.*, "
                        "norm.*) as .pth (read with weights_only=True) or .safetensors; every key and shape "
                        "must match the preset's encoder (paper: ViT-B/14, 37x37+1 positions)")
    p.add_argument("--val-every", type=int, default=None, metavar="N",
                   help="every N steps (and at the end) run the current weights on the val split (nominal, "
                        "every task, --val-trials each; the protocol's episodes, not the test trials) and "
                        "write val_progress.json / val_progress.png in the run directory")
    p.add_argument("--val-trials", type=int, default=1, help="val trials per task at each --val-every (default 1)")
    p.add_argument("--val-tasks", default=None, help="comma-separated tasks for --val-every (default: all)")
    p.add_argument("--resume-from", default=None, metavar="SNAPSHOT",
                   help="seed an --out that holds no checkpoint from a committed snapshot (`slim-policy snapshot`), "
                        "then resume; the demos may sit at another path (same files by name) and --init too "
                        "(same weights)")
    p.add_argument("--data-changed", default=None, metavar="REASON",
                   help="resume over data whose window count (or path) differs from what the run recorded, e.g. "
                        "demos regenerated on a fresh machine; run.json keeps the old and new data, the step and "
                        "REASON under data_changes (the model, schedule and seed must still match)")
    p.add_argument("--stop-at", type=int, default=None, metavar="STEP",
                   help="end this working stretch after step STEP with a checkpoint; the schedule stays --steps/"
                        "--epochs long, so a later run of the same command (another --stop-at, or none) goes on")
    p.add_argument("--no-ema", action="store_true", help="Stage 1 ablation: FDM target from the online encoder")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. vision.image_size=32, vision.encoder.width=64 (the "
                        "encoder kind's own block) or train.stage1.warmup_steps=10 (repeatable; recorded in the run)")
    p.add_argument("--device", default=None, help="cpu | cuda (default: cuda when available)")
    p.add_argument("--keep", type=int, default=3, help="newest checkpoints to keep (default 3)")
    p.add_argument("--keep-every", type=int, default=None, metavar="N",
                   help="also keep every checkpoint at a multiple of N steps (a long run's learning curve)")
    p.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    p.add_argument("--no-plots", action="store_true", help="skip loss.png / diagnostics.png")
    p.add_argument("--lang-cache", default=None, help="on-disk language-embedding cache directory")
    p.add_argument("--language-path", default=None, help="local T5-small directory (paper preset)")


def options_from_args(args: argparse.Namespace) -> TrainOptions:
    return TrainOptions(stage=args.stage, config=args.config, data=args.data, out=args.out, init=args.init,
                        steps=args.steps, epochs=args.epochs, batch_size=args.batch_size, seed=args.seed,
                        workers=args.workers, ema=not args.no_ema, overrides=tuple(args.overrides),
                        device=args.device, keep=args.keep, keep_every=args.keep_every, lang_cache=args.lang_cache,
                        language_path=args.language_path, plots=not args.no_plots, frame_cache=args.frame_cache,
                        vision_weights=args.vision_weights, val_every=args.val_every, val_trials=args.val_trials,
                        val_tasks=tuple(args.val_tasks.split(",")) if args.val_tasks else None,
                        resume_from=args.resume_from, stop_at=args.stop_at,
                        data_changed=args.data_changed)


def run(args: argparse.Namespace) -> int:
    from slim_policy.train.loop import train

    opts = options_from_args(args)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    summary = train(opts)
    if summary["rank"] == 0:
        print(json.dumps(summary, indent=2))
    return 0 if not summary["interrupted"] or summary["stretch_end"] else 130
