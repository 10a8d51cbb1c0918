"""The full tiny run: demonstrations of all five tasks, Stage 1, then Stage 2 from it. Resumable.

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python -m slim_policy.train.tiny_run --out runs/tiny [--demos DIR]

does, in order (each phase skips what is already done, so re-running the same command after an
interruption resumes where it stopped):
  1. ``slim-envs demos --tasks all --per-task 150 --out DEMOS --workers 2`` (the protocol's 224-px JPEG
     demos; DEMOS defaults to OUT/demos, and an already generated directory is reused as it is)
  2. ``slim-policy train --stage 1 --config tiny --data DEMOS --out OUT/stage1 --steps S1``
  3. ``slim-policy train --stage 2 --config tiny --data DEMOS --out OUT/stage2 --init OUT/stage1 --steps S2``
and then prints the evaluation command for the Stage-2 policy. Training resizes the 224-px views to the
preset's 64 px exactly as the policy adapter does at evaluation (slim_policy.vision.preprocess).

Default step counts fit about 3 hours on the shared 2-core development CPU. Measured there with
benchmarks/bench_train.py (tiny preset, MiniLM language encoder, 64 px, global batch 32, bf16, 1 torch
thread, 0 loader workers, demos of all five tasks, load average 4.6): Stage 1 0.78 steps/s, Stage 2
1.81 steps/s (0.65 / 1.7 at load ~6). Hence Stage 1 2,000 steps (~45 min, ~0.4 epoch of the ~149k
windows) and Stage 2 12,000 steps (~1 h 50 min, ~2.6 epochs). The 750 demos themselves took 17 min with
2 workers (4.5 GB at 224 px, JPEG).

On the 224-px JPEG demos each batch of 32 costs ~0.08 s to decode and ~0.025 s to resize, besides the
step itself (2 torch threads, medians of 10 steps: 0.36 s with bf16 autocast, 0.28-0.34 s in fp32).
Hence the default of 1 loader worker, and ``--precision fp32`` where bf16 is slower than fp32, as it
is here. The committed SLIM-tiny reference: Stage 1 with --stage1-steps 1200 (bf16, 0.68 steps/s,
29 min), then ``slim-policy train --stage 2 ... --steps 14000 --set train.precision=fp32 --threads 2
--workers 1`` (1.7-2.3 steps/s, ~2 h). ``--frame-cache`` (0 loader workers then) decodes and resizes each demo's views once (~6 min
the first time every demo is drawn, with the step stalled meanwhile) and keeps them in RAM (5.3 GB
resident for Stage 2); after that a Stage-2 step took a median 0.345 s (2.6-2.8 steps/s against 1.93),
which pays off on runs longer than about half an hour. Scale the step counts with --stage1-steps /
--stage2-steps for another machine; a GPU runs the same with --device cuda (and a larger --batch-size).

``--config cpu`` runs the same phases with the preset built to learn on this CPU (conv encoder, 80 px,
fp32, random shift, frame cache; slim_policy.config / slim_policy.train.config); ``--val-every N`` adds
val-split learning curves (val_progress.json / .png in each stage's run directory).

The paper's ablation "Stage 2 without Stage 1", at equal steps and judged on the val split, is the Stage-2
command without ``--init`` (recorded as ``"ablation": "stage2_only"`` in run.json; its normalisation is then
fitted on the data instead of inherited):

    slim-policy train --stage 2 --config cpu --data DEMOS --out OUT/stage2_only --steps S2 --frame-cache \
        --val-every 1000 --val-trials 2
    slim-envs eval --policy slim:OUT/stage2_only --tasks all --conditions nominal --trials 10 --split val \
        --out OUT/eval_val_stage2_only        # against the same command on OUT/stage2
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from slim_envs.demos.generate import DemoConfig, generate, report_table
from slim_envs.demos.info import collect, write_stats
from slim_envs.protocol import TASKS
from slim_policy.train.config import PRECISIONS
from slim_policy.train.loop import train
from slim_policy.train.config import get_train_config
from slim_policy.train.options import TrainOptions

STAGE1_STEPS, STAGE2_STEPS = 2000, 12000


def make_demos(out: Path, per_task: int, image_size: int, workers: int) -> bool:
    """The nominal demonstrations of every task in ``out`` (generated, or resumed there) with their
    normalisation statistics, through the demos API; False (with the report printed) if a task fell short."""
    reports = generate(DemoConfig(tasks=TASKS, conditions=("nominal",), per_task=per_task, out=str(out),
                                  workers=workers, image_size=image_size))
    print(report_table(reports), flush=True)
    if any(r.status != "built" for r in reports):
        return False
    write_stats(str(out), collect(str(out)))
    return True


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="root directory: OUT/demos, OUT/stage1, OUT/stage2")
    p.add_argument("--config", default="tiny", help="preset of both stages (default tiny; cpu learns faster here)")
    p.add_argument("--val-every", type=int, default=None, help="val-split learning curve every N steps")
    p.add_argument("--val-trials", type=int, default=1, help="val trials per task at each --val-every")
    p.add_argument("--per-task", type=int, default=150, help="demos per task (default 150, the protocol's)")
    p.add_argument("--demos", default=None, help="demo directory (default OUT/demos); generated or resumed there")
    p.add_argument("--image-size", type=int, default=224, help="demo render size (default 224, the protocol's)")
    p.add_argument("--demo-workers", type=int, default=2)
    p.add_argument("--stage1-steps", type=int, default=STAGE1_STEPS)
    p.add_argument("--stage2-steps", type=int, default=STAGE2_STEPS)
    p.add_argument("--batch-size", type=int, default=None, help="global batch (default: the tiny preset's 32)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None,
                   help="DataLoader workers (default 1, which decodes the next JPEG batch while the step "
                        "computes; 0 with --frame-cache, whose cache lives in the training process)")
    p.add_argument("--frame-cache", action=argparse.BooleanOptionalAction, default=None,
                   help="keep every view decoded and resized in RAM (~3.7 GB for the 750 demos at 64 px; "
                        "default: the preset's, on for cpu)")
    p.add_argument("--precision", choices=PRECISIONS, default=None,
                   help="autocast precision of both stages (default: the preset's, fp32 for tiny and cpu: on "
                        "the 2-core development CPU, without avx512_bf16/AMX, bf16 autocast was ~10x slower)")
    p.add_argument("--threads", type=int, default=2,
                   help="torch threads (default 2; use 1 when another job shares a 2-core CPU)")
    p.add_argument("--device", default=None)
    args = p.parse_args(argv)
    out = Path(args.out)
    demos = Path(args.demos) if args.demos else out / "demos"
    if not make_demos(demos, args.per_task, args.image_size, args.demo_workers):
        return 1
    torch.set_num_threads(args.threads)
    overrides = (f"train.precision={args.precision}",) if args.precision else ()
    cache = get_train_config(args.config).frame_cache if args.frame_cache is None else args.frame_cache
    common = dict(config=args.config, data=str(demos), batch_size=args.batch_size, seed=args.seed,
                  val_every=args.val_every, val_trials=args.val_trials,
                  workers=args.workers if args.workers is not None else (0 if cache else 1),
                  device=args.device, overrides=overrides, frame_cache=args.frame_cache)
    for stage, steps, init in ((1, args.stage1_steps, None), (2, args.stage2_steps, str(out / "stage1"))):
        summary = train(TrainOptions(stage=stage, out=str(out / f"stage{stage}"), steps=steps, init=init, **common))
        print(json.dumps(summary), flush=True)
        if summary["interrupted"]:
            return 130
    print(f"evaluate: slim-envs eval --policy slim:{out / 'stage2'} --tasks all --conditions all --trials 10 "
          f"--out {out / 'eval'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
