"""Learning curves on the val split: the current weights, as a policy, on the benchmark's own episodes.

At each ``--val-every`` checkpoint the trainer calls ``evaluate_val``: every task (or ``--val-tasks``) in the
nominal condition, trials 0..K-1 of the **val** split (held-out layouts, seed streams of their own:
slim_envs.protocol), each run by slim_envs' episode runner exactly as `slim-envs eval --split val` would
(the full horizon, the policy's own chunking), so a checkpoint is chosen without touching the test trials.
Results are appended to ``val_progress.json`` and drawn in ``val_progress.png`` beside ``loss.png``.
It runs in the training process (rank 0), on the in-memory model: no checkpoint is re-read.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Sequence

from slim_policy.language import LanguageCache
from slim_policy.model import SlimModel
from slim_policy.normalize import NormStats

VAL_JSON, VAL_PNG = "val_progress.json", "val_progress.png"
CONDITION = "nominal"
POLICY_SEED = 0        # the adapter's noise seed; each episode reseeds from the protocol's policy seed


def evaluate_val(model: SlimModel, stats: NormStats, language: LanguageCache, tasks: Sequence[str],
                 trials: int, device: str) -> dict[str, Any]:
    """Progress (100 x mean trial score) per task and overall, on val trials 0..trials-1."""
    from slim_envs.env import make
    from slim_envs.evaluation.episode import EpisodeKey, run_episode
    from slim_policy.adapter import SlimPolicy

    was_training = model.training
    policy = SlimPolicy(model, stats, language, device=device, seed=POLICY_SEED, source=None)   # sets eval()
    started = time.perf_counter()
    per_task, errors = {}, []
    try:
        for task in tasks:
            env = make(task, CONDITION, 0, split="val")
            try:
                scores = []
                for trial in range(trials):
                    record = run_episode(env, policy, EpisodeKey(task, CONDITION, trial),
                                         policy_timeout_s=None)
                    scores.append(record["score"])
                    if record["error"]:
                        errors.append(f"{task}/{trial}: {record['error'].splitlines()[0]}")
            finally:
                env.close()
            per_task[task] = 100.0 * sum(scores) / len(scores)
    finally:
        model.train(was_training)
    return {"overall": sum(per_task.values()) / len(per_task), "per_task": per_task, "trials": trials,
            "condition": CONDITION, "split": "val", "errors": errors,
            "wall_s": round(time.perf_counter() - started, 1)}


def read_progress(run: Path) -> list[dict]:
    path = run / VAL_JSON
    return json.loads(path.read_text())["points"] if path.is_file() else []


def write_progress(run: Path, points: list[dict]) -> None:
    path = run / VAL_JSON
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"format": "slim-val-progress/1", "points": points}, indent=1) + "\n")
    tmp.replace(path)


def truncate_progress(run: Path, step: int) -> None:
    """After a resume from step N, drop points past N (they are recomputed at the same steps)."""
    points = read_progress(run)
    if any(p["step"] > step for p in points):
        write_progress(run, [p for p in points if p["step"] <= step])


def plot_progress(run: Path, points: list[dict]) -> Path | None:
    if not points:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [p["step"] for p in points]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for task in points[-1]["per_task"]:
        ax.plot(steps, [p["per_task"].get(task, float("nan")) for p in points], marker=".", lw=1, alpha=0.6,
                label=task)
    ax.plot(steps, [p["overall"] for p in points], marker="o", lw=2.5, color="black", label="overall")
    ax.set_ylim(-3, 103)
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("val progress (nominal)")
    ax.set_title(f"{run.name}: val split, {points[-1]['trials']} trial(s) per task")
    ax.legend(fontsize=7, ncol=3)
    fig.subplots_adjust(left=0.09, right=0.98, top=0.92, bottom=0.12)
    fig.savefig(run / VAL_PNG, dpi=110)
    plt.close(fig)
    return run / VAL_PNG
