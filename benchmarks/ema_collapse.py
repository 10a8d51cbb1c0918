"""Stage 1 with and without the EMA target encoder: do the future latents collapse without it?

Trains the same Stage-1 run twice (same data, seed, batches and flow noise), once with the paper's EMA
target (momentum from the config, 0.999) and once with ``--no-ema`` (the FDM target is the online
encoder's own stop-gradient output), then prints the paper's diagnostics on the online encoder's future
latents, averaged over the last ``--tail`` logged evaluations, next to the paper's figures.

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/ema_collapse.py                  # defaults below
    ... benchmarks/ema_collapse.py --data demos/ --steps 600 --batch-size 16 --out runs/ema_collapse

Without --data it generates 2 carrot_in_bowl demos at 64 px. Defaults: tiny preset at 32 px, batch 16,
800 steps, warmup 20, diagnostics every 50 steps, and raised learning rates (vision 3e-3, the rest 1e-3):
the tiny encoder starts from random weights, and at the preset's 1e-4 it barely moves in a short run, so
neither variant can collapse. About 10 minutes on the loaded 2-core CPU (~3 steps/s).

Measured there (2 demos, seed 0; mean of the last 5 evaluations; EMA / no EMA):
  vision 3e-3, rest 1e-3, 800 steps:   effective rank 22.1 / 17.0, top-1 0.484 / 0.504, top-5 0.877 / 0.949,
                                       token cosine 0.213 / 0.215, future MSE 0.063 / 0.222
  all 1e-3, 1500 steps:                effective rank 33.5 / 30.2, top-1 0.364 / 0.477, top-5 0.795 / 0.841,
                                       token cosine 0.097 / 0.121, future MSE 0.025 / 0.035
  the tiny preset's rates, 300 steps:  effective rank 40.4 / 40.4 (no difference: the encoder hardly moved)
The rank gap has the paper's sign but not its size (61.3 / 14.0 after 3 epochs of a DINOv2-B encoder);
unlike the paper, the no-EMA future MSE is higher here (its target keeps moving in these short runs).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import tempfile
from pathlib import Path

import torch

from slim_policy.train.loop import train
from slim_policy.train.options import TrainOptions
from slim_policy.train.plots import read_metrics
from small_demos import small_demos   # benchmarks/ is on sys.path when run as a script

KEYS = ("effective_rank", "top1_energy", "top5_energy", "token_cosine", "future_mse")
PAPER = {"ema": (61.28, 0.097, 0.362, 0.071, 0.245), "no_ema": (13.95, 0.395, 0.674, 0.352, 0.166)}


def run_one(args: argparse.Namespace, data: Path, out: Path, ema: bool) -> dict[str, float]:
    overrides = (f"vision.image_size={args.image_size}", f"train.stage1.warmup_steps={args.warmup}",
                 f"train.diag_every={args.diag_every}", f"train.lr_vision={args.lr_vision}",
                 f"train.lr_action={args.lr_other}", f"train.lr_rest={args.lr_other}", *args.set)
    opts = TrainOptions(stage=1, config=args.config, data=str(data), out=str(out / ("ema" if ema else "no_ema")),
                        steps=args.steps, batch_size=args.batch_size, seed=args.seed, ema=ema,
                        overrides=overrides, workers=args.workers, plots=True)
    train(opts)
    diag = [m["diagnostics"] for m in read_metrics(Path(opts.out) / "metrics.jsonl") if "diagnostics" in m]
    tail = diag[-args.tail:]
    return {k: sum(d[k] for d in tail) / len(tail) for k in KEYS}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="tiny")
    p.add_argument("--data", default=None, help="demo directory (default: generate 2 demos at 64 px)")
    p.add_argument("--out", default=None, help="keep the two runs here (default: a temporary directory)")
    p.add_argument("--steps", type=int, default=800)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--image-size", type=int, default=32)
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--diag-every", type=int, default=50)
    p.add_argument("--lr-vision", type=float, default=3e-3)
    p.add_argument("--lr-other", type=float, default=1e-3, help="action model and the rest")
    p.add_argument("--tail", type=int, default=5, help="average the last this-many diagnostics")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    with contextlib.ExitStack() as stack:
        base = Path(args.out) if args.out else Path(stack.enter_context(tempfile.TemporaryDirectory()))
        data = Path(args.data) if args.data else small_demos(base)
        results = {"ema": run_one(args, data, base, True), "no_ema": run_one(args, data, base, False)}
    print(f"Stage-1 future-latent diagnostics, preset {args.config}, {args.steps} steps, batch {args.batch_size}, "
          f"{args.image_size} px, lr vision {args.lr_vision:g} / other {args.lr_other:g} "
          f"(mean of the last {args.tail} evaluations)")
    print(f"{'':<18}{'EMA':>10}{'no EMA':>10}{'paper EMA':>12}{'paper no EMA':>14}")
    for i, k in enumerate(KEYS):
        print(f"{k:<18}{results['ema'][k]:>10.3f}{results['no_ema'][k]:>10.3f}"
              f"{PAPER['ema'][i]:>12.3f}{PAPER['no_ema'][i]:>14.3f}")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
