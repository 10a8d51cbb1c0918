"""`slim-policy val-curve RUN`: a training run's learning curve on the val split, with paired intervals.

Every checkpoint of RUN at a multiple of ``--every`` steps (and the run's last) is scored by the benchmark's
own runner (``slim-envs eval --split val`` with the same spec, replan and flow steps that the test run will
use) under each ``--conditions`` condition, ``--trials`` trials per task. Each point is an ordinary eval run
folder, RUN/val/step_<N>/, so it resumes, and the episodes are the same at every point: the difference
between two points is paired per (task, trial), and its 95% bootstrap interval says whether the curve moved.

``--watch`` keeps going as training writes checkpoints (run it on the core training leaves free, with
``slim-policy train --keep-every`` equal to ``--every`` so the checkpoints stay), and stops once the run's
last step is scored. The curve is RUN/val_curve.json and RUN/val_curve.png; ``plateau`` there is true when
the newest three points ``--every`` apart (points at multiples of ``--every``: a run scored once every 2,500
steps and later every 5,000 still judges the plateau on points 5,000 apart) differ pairwise by intervals that
all hold 0, on every condition.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slim_policy.checkpoint import CHECKPOINTS_DIR

CURVE_JSON, CURVE_PNG, VAL_DIR = "val_curve.json", "val_curve.png", "val"
FORMAT = "slim-val-curve/1"
PLATEAU_POINTS = 3
POLL_S = 60.0


def checkpoints_to_score(run: Path, every: int) -> list[tuple[int, Path]]:
    """(step, directory) of the run's checkpoints at multiples of ``every`` and of its last step, in order."""
    total = json.loads((run / "run.json").read_text())["identity"]["total_steps"]
    found = []
    for d in sorted((run / CHECKPOINTS_DIR).glob("step_*")):
        step = int(d.name.split("_", 1)[1])
        if (step % every == 0 or step == total) and (d / "model.safetensors").is_file():
            found.append((step, d))
    return found


def _spec(checkpoint: Path, flow_steps: int | None) -> str:
    return f"slim:{checkpoint}" + (f"?flow_steps={flow_steps}" if flow_steps else "")


def score_checkpoint(run: Path, step: int, checkpoint: Path, args: argparse.Namespace) -> Path:
    from slim_envs.evaluation.runner import EvalConfig, run_eval
    from slim_envs.protocol import TASKS

    out = run / VAL_DIR / f"step_{step:08d}"
    cfg = EvalConfig(policy=_spec(checkpoint, args.flow_steps), tasks=tuple(args.tasks or TASKS),
                     conditions=tuple(args.conditions), trials=args.trials, out=str(out), workers=args.workers,
                     replan=args.replan, split="val", figures=False)
    run_eval(cfg, show_progress=not args.quiet)
    return out


def _scores(folder: Path, tasks: Sequence[str], conditions: Sequence[str], trials: int) -> np.ndarray | None:
    """(tasks, conditions, trials) scores of a finished val point, or None while it is incomplete."""
    from slim_envs.evaluation.results import score_grid
    from slim_envs.evaluation.runner import load_episodes

    path = folder / "episodes.jsonl"
    if not path.is_file():
        return None
    records = [r for r in load_episodes(path) if r["task"] in tasks and r["condition"] in conditions
               and int(r["trial"]) < trials]
    return score_grid(records, tasks, conditions)


def curve(run: Path, tasks: Sequence[str], conditions: Sequence[str], trials: int,
          every: int | None = None) -> dict[str, Any]:
    """The curve over every finished point: progress per condition and task, and the paired difference
    to the previous point per condition (100 x mean, 95% interval, sign-flip p). The plateau is judged on
    the points at multiples of ``every`` (all points when None). A point already in the run's
    val_curve.json whose episodes are not on this machine stays in the curve as recorded
    (``"episodes": false``); no change is paired across it and the plateau counts from after it."""
    from slim_envs.leaderboard.stats import paired_difference

    points, spaced, previous = [], [], None
    scored = {}                                     # step -> (tasks, conditions, trials) scores
    for folder in (run / VAL_DIR).glob("step_*"):
        arr = _scores(folder, tasks, conditions, trials)
        if arr is not None:
            scored[int(folder.name.split("_", 1)[1])] = arr
    recorded = {step: point for step, point in _recorded_points(run, tasks, conditions, trials).items()
                if step not in scored}
    for step in sorted(set(scored) | set(recorded)):
        if step in recorded:
            # Its episodes are gone (a lost machine, a snapshot taken before they travelled with it): keep
            # the point as recorded, and pair nothing across it.
            points.append({**recorded[step], "episodes": False})
            previous = None
            if every is None or step % every == 0:
                spaced = []
            continue
        arr = scored[step]
        point: dict[str, Any] = {"step": step, "conditions": {}}
        for j, condition in enumerate(conditions):
            block = {"progress": round(float(arr[:, j].mean()) * 100, 2),
                     "per_task": {t: round(float(arr[i, j].mean()) * 100, 1) for i, t in enumerate(tasks)}}
            if previous is not None:
                diff, ci, p = paired_difference(arr[:, j] - previous[:, j])
                block["vs_previous"] = {"diff": round(diff, 2), "ci": [round(ci[0], 2), round(ci[1], 2)],
                                        "p": round(p, 4)}
            point["conditions"][condition] = block
        points.append(point)
        if every is None or point["step"] % every == 0:
            spaced.append(arr)
        previous = arr
    return {"format": FORMAT, "tasks": list(tasks), "conditions": list(conditions), "trials": trials,
            "points": points, "plateau_every": every, "plateau": plateau(spaced)}


def _recorded_points(run: Path, tasks: Sequence[str], conditions: Sequence[str], trials: int) -> dict[int, dict]:
    """The points of the run's val_curve.json scored on the same grid, by step ({} when there is none)."""
    path = run / CURVE_JSON
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        return {}
    if (data.get("tasks"), data.get("conditions"), data.get("trials")) != (list(tasks), list(conditions), trials):
        return {}
    return {int(p["step"]): p for p in data.get("points", [])}


def plateau(arrays: list[np.ndarray]) -> bool:
    """The newest PLATEAU_POINTS points' scores (tasks, conditions, trials) differ pairwise within intervals
    that hold 0, on every condition."""
    from slim_envs.leaderboard.stats import paired_difference

    if len(arrays) < PLATEAU_POINTS:
        return False
    arrays = arrays[-PLATEAU_POINTS:]
    for a in range(PLATEAU_POINTS):
        for b in range(a + 1, PLATEAU_POINTS):
            for j in range(arrays[a].shape[1]):
                _, ci, _ = paired_difference(arrays[b][:, j] - arrays[a][:, j])
                if not ci[0] <= 0.0 <= ci[1]:
                    return False
    return True


def write_curve(run: Path, data: dict[str, Any]) -> None:
    tmp = run / (CURVE_JSON + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(run / CURVE_JSON)
    if data["points"]:
        _plot(run, data)


def _plot(run: Path, data: dict[str, Any]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    steps = [p["step"] for p in data["points"]]
    for condition in data["conditions"]:
        values = [p["conditions"][condition]["progress"] for p in data["points"]]
        line, = ax.plot(steps, values, marker="o", lw=2, label=condition)
        # The paired interval of each step's change, drawn around the point it moved from.
        for k in range(1, len(steps)):
            vs = data["points"][k]["conditions"][condition].get("vs_previous")
            if vs is None:           # nothing paired across a point whose episodes are gone
                continue
            lo, hi = values[k - 1] + vs["ci"][0], values[k - 1] + vs["ci"][1]
            ax.plot([steps[k]] * 2, [lo, hi], color=line.get_color(), alpha=0.4, lw=5, solid_capstyle="butt")
    # Where the run went on over regenerated data (`train --data-changed`).
    record = json.loads((run / "run.json").read_text()) if (run / "run.json").is_file() else {}
    for change in record.get("data_changes", []):
        if change.get("after_step") is not None:
            ax.axvline(change["after_step"], color="grey", ls="--", lw=1)
            ax.text(change["after_step"], 101, " data regenerated", fontsize=7, color="grey", va="top")
    ax.set_ylim(-3, 103)
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("val progress")
    ax.set_title(f"{run.name}: val, {data['trials']} trials per task; bars = 95% paired interval of the change"
                 + (" (plateau)" if data["plateau"] else ""), fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(run / CURVE_PNG, dpi=110)
    plt.close(fig)


def _finished(run: Path) -> bool:
    total = json.loads((run / "run.json").read_text())["identity"]["total_steps"]
    return (run / VAL_DIR / f"step_{total:08d}" / "results.json").is_file()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN", type=Path, help="a `slim-policy train` run directory (Stage 2)")
    p.add_argument("--every", type=int, default=5000,
                   help="score checkpoints at multiples of N steps and judge the plateau on those points (default 5000)")
    p.add_argument("--trials", type=int, default=16, help="val trials per task and condition (default 16)")
    p.add_argument("--conditions", default="nominal,background", help="comma-separated (default nominal,background)")
    p.add_argument("--tasks", default=None, help="comma-separated tasks (default: all)")
    p.add_argument("--replan", type=int, default=None, help="actions executed per chunk (as the test run will)")
    p.add_argument("--flow-steps", type=int, default=None, help="Euler steps of the sampler (default: the checkpoint's)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--watch", action="store_true", help="keep scoring new checkpoints until the run's last")
    p.add_argument("--quiet", action="store_true")


def run(args: argparse.Namespace) -> int:
    from slim_envs.protocol import CONDITIONS, TASKS

    args.conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    args.tasks = [t.strip() for t in args.tasks.split(",")] if args.tasks else None
    unknown = sorted(set(args.conditions) - set(CONDITIONS)) + sorted(set(args.tasks or ()) - set(TASKS))
    if unknown:
        raise ValueError(f"unknown condition or task: {', '.join(unknown)}")
    if args.every < 1 or args.trials < 1:
        raise ValueError("--every and --trials must be >= 1")
    if not (args.run_dir / "run.json").is_file():
        raise FileNotFoundError(f"{args.run_dir} is not a training run (no run.json)")
    tasks = args.tasks or list(TASKS)
    while True:
        for step, checkpoint in checkpoints_to_score(args.run_dir, args.every):
            if _scores(args.run_dir / VAL_DIR / f"step_{step:08d}", tasks, args.conditions, args.trials) is None:
                score_checkpoint(args.run_dir, step, checkpoint, args)
                write_curve(args.run_dir, curve(args.run_dir, tasks, args.conditions, args.trials, args.every))
        data = curve(args.run_dir, tasks, args.conditions, args.trials, args.every)
        write_curve(args.run_dir, data)
        if not args.watch or _finished(args.run_dir):
            break
        time.sleep(POLL_S)
    for p in data["points"]:
        print(p["step"], "  ".join(f"{c} {b['progress']:.1f}" + (
            f" ({b['vs_previous']['diff']:+.1f} [{b['vs_previous']['ci'][0]:+.1f}, {b['vs_previous']['ci'][1]:+.1f}])"
            if "vs_previous" in b else "") for c, b in p["conditions"].items()))
    print("plateau" if data["plateau"] else "no plateau yet", f"({args.run_dir / CURVE_JSON})")
    return 0
