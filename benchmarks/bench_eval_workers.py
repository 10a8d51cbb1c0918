"""Episodes/hour of `slim-envs eval` with 1 and 2 worker processes, measured in the same run.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_eval_workers.py [--policy expert] [--episodes 8]

Each configuration runs the same episodes (carrot_in_bowl, nominal, trials 0..N-1) into a fresh
directory; the figure is episodes / wall time, including worker start-up (spawned interpreters).
"""
from __future__ import annotations

import argparse
import tempfile
import time

from slim_envs.evaluation.runner import EvalConfig, run_eval


def measure(policy: str, episodes: int, workers: int, tasks: tuple[str, ...]) -> float:
    with tempfile.TemporaryDirectory() as out:
        cfg = EvalConfig(policy=policy, tasks=tasks, conditions=("nominal",), trials=episodes // len(tasks),
                         out=out, workers=workers, figures=False)
        start = time.perf_counter()
        res = run_eval(cfg, show_progress=False)
        elapsed = time.perf_counter() - start
    return len(res["per_episode"]) / elapsed * 3600.0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="expert")
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--tasks", default="carrot_in_bowl")
    args = p.parse_args()
    tasks = tuple(args.tasks.split(","))
    rates = {w: measure(args.policy, args.episodes, w, tasks) for w in (1, 2)}
    print(f"policy {args.policy}, {args.episodes} episodes of {','.join(tasks)} (nominal)")
    for w, r in rates.items():
        print(f"  workers={w}: {r:8.1f} episodes/hour")
    print(f"  speed-up 2 vs 1 worker: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
