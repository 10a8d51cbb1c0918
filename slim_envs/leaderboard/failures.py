"""How an entry's episodes failed, per task: the funnel, the failure labels and the trace metrics (never
ranked). Read from the per-episode ``metrics`` and ``failure`` fields of the stored results file
(``slim_envs.evaluation.trace``); entries evaluated before the traces existed have none (``leaderboard
rescore`` computes them from the action logs).
"""
from __future__ import annotations

import dataclasses
import html
import json
from collections import Counter

from slim_envs.evaluation.trace import FAILURE_LABELS, FUNNEL, funnel_stages

#: trace metrics shown as a mean per task, with their column heading
MEAN_METRICS = (("path_length_m", "path m"), ("rms_jerk", "jerk m/s3"), ("gripper_switches", "gripper switches"),
                ("collateral_contact_steps", "collateral contact steps"), ("max_contact_force_n", "max force N"),
                ("joint_limit_steps", "joint-limit steps"))
NO_METRICS = ("no per-episode metrics (evaluated before the episode traces existed; `slim-envs leaderboard "
              "rescore` computes them from the action logs)")


@dataclasses.dataclass(frozen=True)
class TaskFailures:
    task: str
    episodes: int
    funnel: dict[str, float]        # stage -> share of the task's episodes (0..1)
    labels: Counter
    means: dict[str, float]


def summarize(records: list[dict], conditions=None) -> list[TaskFailures]:
    """Per task (in first-seen order), over the episodes that carry metrics (of ``conditions`` if given)."""
    by_task: dict[str, list[dict]] = {}
    for rec in records:
        if rec.get("metrics") is None or (conditions is not None and rec.get("condition") not in conditions):
            continue
        by_task.setdefault(rec["task"], []).append(rec)
    out = []
    for task, recs in by_task.items():
        stages = [funnel_stages(r) for r in recs]
        funnel = {s: sum(st[s] for st in stages) / len(recs) for s in FUNNEL}
        means = {k: sum(float(r["metrics"].get(k) or 0.0) for r in recs) / len(recs) for k, _ in MEAN_METRICS}
        out.append(TaskFailures(task, len(recs), funnel, Counter(r.get("failure") for r in recs), means))
    return out


def records_of(engine, entry_id: int) -> list[dict]:
    from slim_envs.leaderboard import storage   # local: sqlalchemy only for board commands
    return [r for r in json.loads(storage.results_json(engine, entry_id)).get("per_episode", [])
            if isinstance(r, dict)]


def _labels_text(labels: Counter) -> str:
    return ", ".join(f"{name} {labels[name]}" for name in FAILURE_LABELS if labels.get(name)) or "-"


def format_text(name: str, summary: list[TaskFailures]) -> str:
    """A plain-text block for ``leaderboard show --metrics``."""
    if not summary:
        return f"{name}: {NO_METRICS}"
    head = (f"{'task':<16}{'n':>4}  " + "".join(f"{s:>10}" for s in FUNNEL)
            + "".join(f"  {h}" for _, h in MEAN_METRICS))
    lines = [f"{name} (funnel: share of episodes that got at least this far, %; then means per episode)", head]
    for t in summary:
        lines.append(f"{t.task:<16}{t.episodes:>4}  " + "".join(f"{100 * t.funnel[s]:>10.0f}" for s in FUNNEL)
                     + "".join(f"  {t.means[k]:>{len(h)}.2f}" for k, h in MEAN_METRICS))
    lines.append("failure labels:")
    lines += [f"  {t.task:<16}{_labels_text(t.labels)}" for t in summary]
    return "\n".join(lines)


def funnel_html(summary: list[TaskFailures]) -> str:
    if not summary:
        return f"<p>{html.escape(NO_METRICS)}</p>"
    head = "<th class=\"left\">task</th><th>episodes</th>" + "".join(f"<th>{s}</th>" for s in FUNNEL)
    rows = []
    for t in summary:
        cells = "".join(f'<td><span class="bar" style="width:{100 * t.funnel[s]:.0f}px"></span> '
                        f"{100 * t.funnel[s]:.0f}%</td>" for s in FUNNEL)
        rows.append(f'<tr><td class="left">{html.escape(t.task)}</td><td>{t.episodes}</td>{cells}</tr>')
    return f'<table id="funnel"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def labels_html(summary: list[TaskFailures]) -> str:
    if not summary:
        return ""
    used = [name for name in FAILURE_LABELS if any(t.labels.get(name) for t in summary)]
    head = "<th class=\"left\">task</th>" + "".join(f"<th>{html.escape(n)}</th>" for n in used) + "".join(
        f"<th>{html.escape(h)}</th>" for _, h in MEAN_METRICS)
    rows = []
    for t in summary:
        cells = "".join(f"<td>{t.labels.get(n, 0)}</td>" for n in used)
        means = "".join(f"<td>{t.means[k]:.2f}</td>" for k, _ in MEAN_METRICS)
        rows.append(f'<tr><td class="left">{html.escape(t.task)}</td>{cells}{means}</tr>')
    return f'<table id="failures"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'
