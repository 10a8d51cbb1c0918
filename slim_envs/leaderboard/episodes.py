"""Checks of the per-episode records of a results file against the protocol.

Each check appends a plain-words problem naming the episode (``task/condition/trial``) and the field, so
a rejected submission says exactly what is wrong. Nothing here trusts the results file: seeds are
re-derived from ``slim_envs.protocol``, milestone scores and horizons come from the task classes.
"""
from __future__ import annotations

import re

from slim_envs import protocol
from slim_envs.evaluation.trace import FAILURE_LABELS
from slim_envs.leaderboard.grid import Grid
from slim_envs.tasks import get_task_class

HEX64 = re.compile(r"[0-9a-f]{64}")
REQUIRED_FIELDS = ("task", "condition", "trial", "seed", "perturbation_seed", "policy_seed", "score",
                   "milestones", "steps", "error", "layout_digest", "final_state_digest")


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def task_facts(tasks) -> tuple[dict, dict, list[str]]:
    """(horizon per task, {milestone name: score} per task, problems) from this package's task classes."""
    horizons, milestones, problems = {}, {}, []
    for task in tasks:
        try:
            info = get_task_class(task).INFO
        except ValueError as exc:
            problems.append(f"task {task!r} cannot be checked: {exc}")
            continue
        horizons[task] = info.horizon
        milestones[task] = {m.name: float(m.score) for m in info.milestones}
    return horizons, milestones, problems


def check_seeds(rec: dict, where: str, problems: list[str]) -> None:
    task, cond, trial = rec["task"], rec["condition"], rec["trial"]
    expected = protocol.episode_seeds(task, trial, cond).record()
    functions = {"seed": "layout_seed", "perturbation_seed": "perturbation_seed", "policy_seed": "policy_seed"}
    for field, want in expected.items():
        func = functions[field]
        if rec[field] != want:
            problems.append(f"{where}: {field} is {rec[field]!r} but slim_envs.protocol.{func} gives {want}")


def check_score(rec: dict, where: str, horizon: int, scores: dict[str, float], problems: list[str]) -> None:
    """Score in {0, 0.5, 1}, equal to the furthest milestone reached (0 for an errored episode);
    milestone names and steps valid; steps equal to the horizon unless the task was completed or failed."""
    score, milestones, steps, error = rec["score"], rec["milestones"], rec["steps"], rec["error"]
    if not _is_number(score) or float(score) not in protocol.MILESTONE_SCORES:
        problems.append(f"{where}: score {score!r} is not one of {list(protocol.MILESTONE_SCORES)}")
        return
    if not isinstance(milestones, dict):
        problems.append(f"{where}: milestones must be an object of milestone -> step, got {milestones!r}")
        return
    if not _is_int(steps) or not 0 <= steps <= horizon:
        problems.append(f"{where}: steps {steps!r} is not an integer in 0..{horizon} (the task's horizon)")
        return
    if error is not None and not isinstance(error, str):
        problems.append(f"{where}: error must be null or text, got {error!r}")
        return
    for name, step in milestones.items():
        if name not in scores:
            problems.append(f"{where}: milestone {name!r} is not one of the task's ({', '.join(scores)})")
            return
        if not _is_int(step) or not 0 <= step <= steps:
            problems.append(f"{where}: milestone {name!r} was reached at step {step!r}, outside 0..{steps}")
            return
    furthest = 0.0 if error else max((scores[m] for m in milestones), default=0.0)
    if float(score) != furthest:
        why = "an errored episode scores 0" if error else \
            f"the furthest milestone reached ({', '.join(milestones) or 'none'}) gives {furthest:g}"
        problems.append(f"{where}: score is {score:g} but {why}")
    # A re-scored episode whose log ends early (``leaderboard.rescore``) is scored on its logged steps: fewer
    # steps can only lower a latched score, so accepting it favours no one.
    cut = bool((rec.get("rescored") or {}).get("log_ends_early"))
    if not error and furthest < max(scores.values()) and steps != horizon and not cut:
        problems.append(f"{where}: the episode stopped at step {steps} without completing the task or an error; "
                        f"it must run to the horizon ({horizon})")


def check_records(records, grid: Grid, problems: list[str]) -> list[dict]:
    """Validate every record; returns the records keyed well enough to be stored (or problems)."""
    if not isinstance(records, list):
        problems.append("per_episode must be a list of episode records")
        return []
    horizons, milestone_scores, fact_problems = task_facts(grid.tasks)
    problems.extend(fact_problems)
    seen: dict[tuple, int] = {}
    good = []
    for i, rec in enumerate(records):
        where = f"per_episode[{i}]"
        if not isinstance(rec, dict):
            problems.append(f"{where} is not an object")
            continue
        missing = [f for f in REQUIRED_FIELDS if f not in rec]
        if missing:
            problems.append(f"{where} lacks the field(s) {', '.join(missing)}")
            continue
        key = (rec["task"], rec["condition"], rec["trial"])
        where = f"episode {key[0]}/{key[1]}/{key[2]}"
        if rec["task"] not in grid.tasks or rec["condition"] not in grid.conditions \
                or not _is_int(rec["trial"]) or not 0 <= rec["trial"] < grid.trials:
            problems.append(f"{where} is outside the declared grid ({grid.describe()})")
            continue
        if key in seen:
            problems.append(f"{where} appears twice (per_episode[{seen[key]}] and per_episode[{i}])")
            continue
        seen[key] = i
        check_seeds(rec, where, problems)
        if rec["task"] in horizons:
            check_score(rec, where, horizons[rec["task"]], milestone_scores[rec["task"]], problems)
        if rec.get("failure") is not None and rec["failure"] not in FAILURE_LABELS:
            problems.append(f"{where}: failure {rec['failure']!r} is not one of {', '.join(FAILURE_LABELS)}")
        for field in ("layout_digest", "final_state_digest"):
            if not isinstance(rec[field], str) or not HEX64.fullmatch(rec[field]):
                problems.append(f"{where}: {field} is not a sha256 hex digest")
        good.append(rec)
    missing_keys = [k for k in grid.keys() if k not in seen]
    if missing_keys:
        shown = ", ".join("/".join(map(str, k)) for k in missing_keys[:8])
        more = f" and {len(missing_keys) - 8} more" if len(missing_keys) > 8 else ""
        problems.append(f"{len(missing_keys)} episode(s) of the declared grid are missing: {shown}{more}")
    check_paired_layouts(good, problems)
    return good


def check_paired_layouts(records: list[dict], problems: list[str]) -> None:
    """Trial i of a task has the same object layout in every condition (paired twins)."""
    by_trial: dict[tuple, dict[str, str]] = {}
    for rec in records:
        by_trial.setdefault((rec["task"], rec["trial"]), {})[rec["condition"]] = rec["layout_digest"]
    for (task, trial), digests in by_trial.items():
        if len(set(digests.values())) > 1:
            detail = ", ".join(f"{c} {d[:12]}" for c, d in digests.items())
            problems.append(f"trial {task}/{trial}: layout_digest differs across conditions ({detail}); "
                            "the conditions of one trial must share the object layout")
