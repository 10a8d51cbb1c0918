"""Training throughput of a preset on this machine: optimiser steps/s of Stage 1 and Stage 2, measured
through the real trainer (data loading, the preset's autocast precision, AdamW, EMA, metrics), and what
fits in a budget. Prints steps/s and samples/s per stage, with the preset's image size and precision.

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_train.py                 # tiny, batch 32
    ... benchmarks/bench_train.py --data demos/ --batch-size 32 --steps 30 --threads 2 --workers 1

    ... benchmarks/bench_train.py --config cpu --demo-size 224 --frame-cache --set max_obs_positions=577 \
            --set vision.image_size=96        # overrides apply in order: room for the tokens first

Without --data it generates 2 carrot_in_bowl demos at --demo-size px (default 64) into a temporary directory. The first
``--warmup`` steps of each stage are excluded (allocator and cache warm-up). Figures depend on the load:
the load average is printed next to them.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import torch

from slim_policy.train.loop import train
from slim_policy.train.options import TrainOptions
from small_demos import small_demos   # benchmarks/ is on sys.path when run as a script


def measure(stage: int, args: argparse.Namespace, data: Path, base: Path, init: str | None) -> dict:
    stamps: list[float] = []
    opts = TrainOptions(stage=stage, config=args.config, data=str(data), out=str(base / f"stage{stage}"),
                        steps=args.warmup + args.steps, batch_size=args.batch_size, workers=args.workers,
                        overrides=tuple(args.set), init=init, plots=False, device=args.device,
                        frame_cache=args.frame_cache)
    train(opts, on_step=lambda step, record: stamps.append(time.perf_counter()))
    timed = stamps[args.warmup:]
    steps_per_s = (len(timed) - 1) / (timed[-1] - timed[0])
    batch = args.batch_size
    return {"stage": stage, "steps_per_s": round(steps_per_s, 3), "samples_per_s": round(steps_per_s * batch, 1),
            "steps_in_budget": int(steps_per_s * args.budget_h * 3600)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="tiny")
    p.add_argument("--data", default=None, help="demo directory (default: generate 2 demos at --demo-size px)")
    p.add_argument("--demo-size", type=int, default=64,
                   help="render size of the generated demos (224 = the protocol's, so the resize is timed too)")
    p.add_argument("--frame-cache", action="store_true",
                   help="train from the frame cache (decode + resize once; the first epoch's draws fill it "
                        "and are inside --warmup only when the demos are small)")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--steps", type=int, default=20, help="timed steps per stage")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--device", default=None)
    p.add_argument("--budget-h", type=float, default=3.0, help="hours to convert steps/s into steps")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory(prefix="bench-train-") as tmp:
        base = Path(tmp)
        data = Path(args.data) if args.data else small_demos(base, args.demo_size)
        s1 = measure(1, args, data, base, None)
        s2 = measure(2, args, data, base, str(base / "stage1"))
    from slim_policy.train.options import resolve_configs
    model_cfg, train_cfg = resolve_configs(TrainOptions(stage=1, config=args.config, data="", out="",
                                                        overrides=tuple(args.set)))
    print(json.dumps({"config": args.config, "image_size": model_cfg.vision.image_size,
                      "vision": model_cfg.vision.kind, "precision": train_cfg.precision,
                      "frame_cache": args.frame_cache, "batch_size": args.batch_size, "threads": args.threads,
                      "workers": args.workers, "overrides": args.set, "load_average": os.getloadavg(),
                      "stage1": s1, "stage2": s2}, indent=2))


if __name__ == "__main__":
    main()
