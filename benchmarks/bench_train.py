"""Training throughput of a preset on this machine: optimiser steps/s of Stage 1 and Stage 2, measured
through the real trainer (data loading, the preset's autocast precision, AdamW, EMA, metrics), and what
fits in a budget. Prints steps/s and samples/s per stage, with the preset's image size and precision.

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_train.py                 # tiny, batch 32
    ... benchmarks/bench_train.py --data demos/ --batch-size 32 --steps 30 --threads 2 --workers 1

    ... benchmarks/bench_train.py --config cpu --demo-size 224 --frame-cache --set max_obs_positions=577 \
            --set vision.image_size=96        # overrides apply in order: room for the tokens first

    ... benchmarks/bench_train.py --config cpu --levers --rounds 3 --steps 12    # Stage-2 lever table
    ... benchmarks/bench_train.py --config cpu --trunks --rounds 3 --steps 12    # wider / deeper trunks

``--levers``: Stage-2 samples/s of the preset's recipe against each step-cost lever and the levers together
(LEVERS below), from one Stage-1 checkpoint, interleaved: each round runs every lever once, in order, and a
lever's figure is the median of its rounds, so a load that comes and goes hits them alike. A latent-cache
lever builds its draw in its first step (excluded with the warm-up); the build is timed on its own and
printed per window, with what a whole run of --epochs over --windows windows costs with each lever.
``--trunks``: the same table for wider and deeper trunks (TRUNKS below), each from a Stage-1 checkpoint of
its own shape, with its parameter count: what a bigger model costs per step before any of its steps are
spent on learning.

Without --data it generates 2 carrot_in_bowl demos at --demo-size px (default 64) into a temporary directory. The first
``--warmup`` steps of each stage are excluded (allocator and cache warm-up). Figures depend on the load:
the load average is printed next to them.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch

from slim_policy.train.loop import train
from slim_policy.train.options import TrainOptions, resolve_configs
from small_demos import small_demos   # benchmarks/ is on sys.path when run as a script


# name -> (training-config overrides, torch threads). "recipe" is the preset's own Stage 2.
LEVERS: dict[str, tuple[tuple[str, ...], int]] = {
    "recipe": ((), 1),
    "frozen encoder": (("train.freeze_vision=true",), 1),
    "frozen + latent cache": (("train.freeze_vision=true", "train.latent_draws=1"), 1),
    "2 threads": ((), 2),
    "frozen + latent cache, 2 threads": (("train.freeze_vision=true", "train.latent_draws=1"), 2),
}


# The preset's trunk (128 wide, 2 blocks, 4 heads) against wider and deeper ones; heads stay 32 wide.
TRUNKS: dict[str, tuple[tuple[str, ...], int]] = {
    "trunk 128 x 2 (recipe)": ((), 1),
    "trunk 192 x 2": (("trunk.width=192", "trunk.heads=6"), 1),
    "trunk 256 x 2": (("trunk.width=256", "trunk.heads=8"), 1),
    "trunk 128 x 4": (("trunk.depth=4",), 1),
    "trunk 192 x 3": (("trunk.width=192", "trunk.heads=6", "trunk.depth=3"), 1),
}


def _model_overrides(overrides: tuple[str, ...]) -> tuple[str, ...]:
    """The overrides that change the model's shape (training-config ones start with ``train.``)."""
    return tuple(o for o in overrides if not o.startswith("train."))


def _uses_latent_cache(overrides: tuple[str, ...]) -> bool:
    return any("latent_draws" in o for o in overrides)


def _params(args: argparse.Namespace, overrides: tuple[str, ...]) -> int:
    from slim_policy.model import build_model

    model_cfg, _ = resolve_configs(TrainOptions(stage=2, config=args.config, data="", out="",
                                                overrides=tuple(args.set) + overrides))
    return sum(p.numel() for p in build_model(model_cfg).parameters())


def _stamped_run(stage: int, args: argparse.Namespace, data: Path, out: Path, init: str | None,
                 overrides: tuple[str, ...] = ()) -> list[float]:
    stamps: list[float] = [time.perf_counter()]
    opts = TrainOptions(stage=stage, config=args.config, data=str(data), out=str(out),
                        steps=args.warmup + args.steps, batch_size=args.batch_size, workers=args.workers,
                        overrides=tuple(args.set) + overrides, init=init, plots=False, device=args.device,
                        frame_cache=args.frame_cache)
    train(opts, on_step=lambda step, record: stamps.append(time.perf_counter()))
    return stamps


def _rate(stamps: list[float], warmup: int) -> float:
    """Steps/s over the timed steps (stamps[0] is the run's start, stamps[k] the end of step k)."""
    timed = stamps[1 + warmup:]
    return (len(timed) - 1) / (timed[-1] - timed[0])


def measure(stage: int, args: argparse.Namespace, data: Path, base: Path, init: str | None) -> dict:
    steps_per_s = _rate(_stamped_run(stage, args, data, base / f"stage{stage}", init), args.warmup)
    batch = args.batch_size
    return {"stage": stage, "steps_per_s": round(steps_per_s, 3), "samples_per_s": round(steps_per_s * batch, 1),
            "steps_in_budget": int(steps_per_s * args.budget_h * 3600)}


def lever_table(args: argparse.Namespace, data: Path, base: Path,
                variants: dict[str, tuple[tuple[str, ...], int]] = LEVERS) -> dict:
    """Stage-2 samples/s of each variant, interleaved over --rounds; the first variant is the baseline."""
    short = argparse.Namespace(**{**vars(args), "steps": 2, "warmup": 0})
    inits: dict[tuple[str, ...], str] = {}
    for overrides, _ in variants.values():         # one Stage-1 checkpoint per model shape
        shape = _model_overrides(overrides)
        if shape not in inits:
            inits[shape] = str(base / f"stage1-{len(inits)}")
            _stamped_run(1, short, data, Path(inits[shape]), None, shape)
    rates: dict[str, list[float]] = {name: [] for name in variants}
    for r in range(args.rounds):
        for k, (name, (overrides, threads)) in enumerate(variants.items()):
            torch.set_num_threads(threads)
            init = inits[_model_overrides(overrides)]
            rates[name].append(_rate(_stamped_run(2, args, data, base / f"round{r}-lever{k}", init, overrides),
                                     args.warmup))
    cached = any(_uses_latent_cache(overrides) for overrides, _ in variants.values())
    build = ({threads: _cache_build_s_per_window(args, data, inits[()], threads) for threads in (1, 2)}
             if cached else {})
    torch.set_num_threads(args.threads)
    windows = _windows(data, args)
    base_rate = statistics.median(next(iter(rates.values()))) * args.batch_size
    rows = {}
    for name, (overrides, threads) in variants.items():
        samples_per_s = statistics.median(rates[name]) * args.batch_size
        row = {"threads": threads, "overrides": list(overrides), "params": _params(args, overrides),
               "samples_per_s": round(samples_per_s, 1), "x_recipe": round(samples_per_s / base_rate, 2),
               "rounds": [round(x * args.batch_size, 1) for x in rates[name]]}
        if _uses_latent_cache(overrides):
            row["cache_build_s_per_window"] = round(build[threads], 6)
        run_samples = args.epochs * args.run_windows
        hours = run_samples / samples_per_s / 3600
        if "cache_build_s_per_window" in row:
            hours += args.draws * row["cache_build_s_per_window"] * args.run_windows / 3600
        row[f"hours_for_{args.epochs:g}_epochs"] = round(hours, 1)
        rows[name] = row
    return {"windows_in_bench_data": windows, "run_windows": args.run_windows, "draws": args.draws, "levers": rows}


def _cache_build_s_per_window(args: argparse.Namespace, data: Path, init: str, threads: int) -> float:
    """Seconds per window to build one latent draw (the trainer's own LatentCache, on Stage 1's encoder)."""
    from slim_policy.adapter import VIEWS
    from slim_policy.checkpoint import resolve_checkpoint
    from slim_policy.model import build_model
    from slim_policy.train.data import build_dataset
    from slim_policy.train.latent_cache import LatentCache
    from slim_policy.train.loop import load_init
    from slim_policy.train.options import frame_cache_on

    opts = TrainOptions(stage=2, config=args.config, data=str(data), out="", overrides=tuple(args.set),
                        frame_cache=args.frame_cache)
    model_cfg, train_cfg = resolve_configs(opts)
    dataset = build_dataset(str(data), model_cfg, 2, frame_cache=frame_cache_on(opts, train_cfg))
    model = build_model(model_cfg)
    load_init(model, resolve_checkpoint(init))
    torch.set_num_threads(threads)
    cache = LatentCache(dataset, model.encode_views, VIEWS, model_cfg.vision.image_size, 2, 0,
                        train_cfg.shift_pad, train_cfg.color_jitter, quiet=True)
    cache.latents(0, torch.tensor([0]))                  # the first draw fills the frame cache too
    started = time.perf_counter()
    cache.latents(1, torch.tensor([0]))
    return (time.perf_counter() - started) / len(dataset)


def _windows(data: Path, args: argparse.Namespace) -> int:
    from slim_policy.train.data import build_dataset

    model_cfg, _ = resolve_configs(TrainOptions(stage=2, config=args.config, data="", out="", overrides=tuple(args.set)))
    return len(build_dataset(str(data), model_cfg, 2))


def print_levers(table: dict) -> None:
    hours_key = next(k for k in next(iter(table["levers"].values())) if k.startswith("hours_for_"))
    print(f"\n| lever | threads | parameters | Stage-2 samples/s | x recipe | {hours_key.replace('_', ' ')} |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, row in table["levers"].items():
        print(f"| {name} | {row['threads']} | {row['params'] / 1e6:.2f}M | {row['samples_per_s']} | "
              f"{row['x_recipe']} | {row[hours_key]} |")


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
    p.add_argument("--levers", action="store_true", help="the Stage-2 lever table instead of the two stages")
    p.add_argument("--trunks", action="store_true", help="the same table for wider and deeper trunks")
    p.add_argument("--rounds", type=int, default=3, help="--levers: interleaved rounds (median reported)")
    p.add_argument("--epochs", type=float, default=15, help="--levers: epochs of the run the hours are for")
    p.add_argument("--run-windows", type=int, default=144_529,
                   help="--levers: training windows of that run (default: the 750 benchmark demos at H=8)")
    p.add_argument("--draws", type=int, default=4, help="--levers: latent draws of that run")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory(prefix="bench-train-") as tmp:
        base = Path(tmp)
        data = Path(args.data) if args.data else small_demos(base, args.demo_size)
        if args.levers or args.trunks:
            table = lever_table(args, data, base, TRUNKS if args.trunks else LEVERS)
            print(json.dumps({"config": args.config, "batch_size": args.batch_size, "steps": args.steps,
                              "warmup": args.warmup, "rounds": args.rounds, "overrides": args.set,
                              "load_average": os.getloadavg(), "torch": torch.__version__, **table}, indent=2))
            print_levers(table)
            return
        s1 = measure(1, args, data, base, None)
        s2 = measure(2, args, data, base, str(base / "stage1"))
    model_cfg, train_cfg = resolve_configs(TrainOptions(stage=1, config=args.config, data="", out="",
                                                        overrides=tuple(args.set)))
    print(json.dumps({"config": args.config, "image_size": model_cfg.vision.image_size,
                      "vision": model_cfg.vision.kind, "precision": train_cfg.precision,
                      "frame_cache": args.frame_cache, "batch_size": args.batch_size, "threads": args.threads,
                      "workers": args.workers, "overrides": args.set, "load_average": os.getloadavg(),
                      "stage1": s1, "stage2": s2}, indent=2))


if __name__ == "__main__":
    main()
