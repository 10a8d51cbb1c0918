"""Samples/s of the demo training loader (slim_policy.demo_dataset) with 0 and 2 DataLoader workers.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_demo_loader.py [--dir DEMOS] [--image-size 224]
        [--demos 2] [--horizon 16] [--batch-size 32] [--batches 20]

Without --dir it first generates --demos carrot_in_bowl demos at --image-size into a temporary
directory (timed too: demos/hour on one worker and bytes per demo). Each loader configuration reads
--batches shuffled batches after one warm-up batch; a sample is both views now and at t+H (4 frames,
decoded from JPEG by default), proprio and the action chunk. The figure includes worker start-up only in the warm-up.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from slim_policy.demo_dataset import DemoWindowDataset


def generate(out: Path, demos: int, image_size: int) -> None:
    from slim_envs.demos.generate import DemoConfig, generate as run
    cfg = DemoConfig(tasks=("carrot_in_bowl",), conditions=("nominal",), per_task=demos, out=str(out),
                     image_size=image_size)
    start = time.perf_counter()
    [report] = run(cfg, show_progress=False)
    elapsed = time.perf_counter() - start
    size = sum(p.stat().st_size for p in out.glob("*.hdf5"))
    print(f"generated {report.demos} demos at {image_size}x{image_size} in {elapsed:.1f} s on one worker "
          f"({report.demos / elapsed * 3600:.0f} demos/hour incl. start-up, {report.attempts} attempts); "
          f"{size / report.demos / 1e6:.1f} MB per demo")


def measure(ds: DemoWindowDataset, workers: int, batch_size: int, batches: int) -> float:
    loader = DataLoader(ds, batch_size=batch_size, shuffle=True, num_workers=workers,
                        generator=torch.Generator().manual_seed(0), persistent_workers=workers > 0)
    it = iter(loader)
    next(it)   # warm-up: worker start-up and first file opens
    start = time.perf_counter()
    n = 0
    for _ in range(batches):
        try:
            batch = next(it)
        except StopIteration:
            it = iter(loader)
            batch = next(it)
        n += len(batch["t"])
    return n / (time.perf_counter() - start)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dir", default=None, help="an existing demo directory (default: generate one)")
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--demos", type=int, default=2)
    p.add_argument("--horizon", type=int, default=16)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--batches", type=int, default=20)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(args.dir) if args.dir else Path(tmp)
        if not args.dir:
            generate(directory, args.demos, args.image_size)
        ds = DemoWindowDataset(directory, horizon=args.horizon)
        size = ds[0]["workspace_rgb"].shape[-1]
        print(f"loader: {len(ds)} samples from {len(ds.demos)} demos, {size}x{size} views, horizon {args.horizon}, "
              f"batch {args.batch_size}, {torch.get_num_threads()} torch threads")
        for workers in (0, 2):
            print(f"  num_workers={workers}: {measure(ds, workers, args.batch_size, args.batches):8.1f} samples/s")


if __name__ == "__main__":
    main()
