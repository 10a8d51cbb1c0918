"""Re-score an entry under the current detectors by replaying its action logs (``leaderboard rescore``).

When a detector changes, the protocol version moves and the entries made under the older version are
refused by ``submit`` (the board marks those already stored). Their episodes need not be re-run: the
runner records every executed action and the physics does not depend on the detectors, so stepping a log
under the current package reproduces the episode and the current detectors decide its score. The
re-scored results are an entry of the current version, stored beside the old one, whose every episode
carries ``rescored`` (its old score, milestones and steps) and whose folder holds ``RESCORE.md``, the old
and new score of every episode.

One case cannot be replayed in full: an episode that the old detectors ended on "full completion" which
the current ones do not confirm. The policy's actions after that step were never recorded, so the
re-scored episode ends with its log (``rescored.log_ends_early``); its score is what the current
detectors verified within the log, a lower bound of what the policy would have scored (milestones are
latched, so more steps can only raise it). An episode the current detectors end earlier is cut there,
and its log with it.
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from slim_envs import protocol
from slim_envs.evaluation.provenance import protocol_block
from slim_envs.evaluation.results import aggregate, markdown_table, sort_records
from slim_envs.leaderboard import action_logs, storage
from slim_envs.progress import progress_bar

RESCORE_NOTE = "RESCORE.md"


@dataclasses.dataclass(frozen=True)
class Source:
    """What a re-score starts from: an entry's results and its episodes with their action logs."""
    name: str
    results: dict
    records: list[dict]        # per_episode records, each with "actions" (steps, 7) float32
    folder: Path | None        # the results folder (None: an entry of the database)


def source_from_folder(path) -> Source:
    """The results folder (or its results.json) of an entry of any protocol version, with its action logs."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    try:
        results = json.loads((folder / "results.json").read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"no results file at {folder / 'results.json'}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{folder / 'results.json'} is not valid JSON ({exc})") from None
    records = results.get("per_episode")
    if not isinstance(records, list) or not records:
        raise ValueError(f"{folder / 'results.json'} holds no per_episode records to re-score")
    problems: list[str] = []
    out = []
    for rec in records:
        key = "/".join(str(rec.get(k)) for k in ("task", "condition", "trial"))
        blob = action_logs.load_for_episode(folder, rec, f"episode {key}", problems)
        if blob is not None:
            out.append({**rec, "actions": action_logs.from_bytes(blob)})
    if problems:
        raise ValueError(f"{folder} cannot be re-scored: " + "; ".join(problems[:5])
                         + (f" (and {len(problems) - 5} more)" if len(problems) > 5 else ""))
    return Source(folder.name, results, out, folder)


def source_from_entry(engine, ident) -> Source:
    entry = storage.get_entry(engine, ident)
    if not entry.has_action_logs:
        raise ValueError(f"entry {entry.id} ({entry.name!r}) has no action logs to replay, so it cannot be "
                         "re-scored; evaluate the policy again with `slim-envs eval --record-actions`")
    results = json.loads(storage.results_json(engine, entry.id))
    by_key = {(r["task"], r["condition"], r["trial"]): r for r in results.get("per_episode", [])}
    records = [{**by_key[(r["task"], r["condition"], r["trial"])], "actions": r["actions"]}
               for r in storage.episode_records(engine, entry.id)]
    return Source(entry.name, results, records, None)


def replay_record(env, rec: dict) -> tuple[dict, np.ndarray]:
    """The episode of ``rec`` stepped from its log under the current detectors: (new record, executed log)."""
    from slim_envs.evaluation.trace import EpisodeTrace   # local: MuJoCo only for a replay
    actions = np.asarray(rec["actions"], np.float32)
    env.set_trial(rec["trial"])
    ts = env.reset()
    trace = EpisodeTrace(env)
    done = 0
    for action in actions:
        if ts.last():
            break
        ts = env.step(action)
        trace.observe(action)
        done += 1
    summary = env.episode_summary()
    error = rec.get("error")
    horizon = env.task.INFO.horizon
    ends_early = not error and not ts.last() and summary["steps"] < horizon
    new = {key: rec[key] for key in ("task", "condition", "trial") if key in rec}
    new.update(protocol.episode_seeds(rec["task"], rec["trial"], rec["condition"]).record())
    new.update({
        "score": 0.0 if error else summary["score"], "milestones": summary["milestones"],
        "steps": summary["steps"],
        **{k: rec.get(k) for k in ("wall_time_s", "policy_time_s", "sim_time_s")},
        "error": error, "layout_digest": summary["layout_digest"],
        "final_state_digest": summary["final_state_digest"], "final_qpos": summary["final_qpos"],
        "actions_path": rec.get("actions_path"),
        **trace.summary(error),
        "rescored": {"old_score": rec.get("score"), "old_milestones": rec.get("milestones"),
                     "old_steps": rec.get("steps"), "log_ends_early": bool(ends_early)},
    })
    return new, actions[:done]


@dataclasses.dataclass(frozen=True)
class Rescored:
    results: dict
    logs: dict          # (task, condition, trial) -> executed actions

    def changes(self) -> dict[tuple[float, float], int]:
        """(old score, new score) -> episodes, for the episodes whose score changed."""
        out: dict = {}
        for r in self.results["per_episode"]:
            old, new = float(r["rescored"]["old_score"]), float(r["score"])
            if old != new:
                out[(old, new)] = out.get((old, new), 0) + 1
        return dict(sorted(out.items()))

    def summary(self) -> str:
        rs = self.results["per_episode"]
        changes = self.changes()
        early = sum(r["rescored"]["log_ends_early"] for r in rs)
        text = (f"re-scored {len(rs)} episodes from their action logs under protocol v{protocol.PROTOCOL_VERSION}: "
                f"{sum(changes.values())} changed score"
                + (" (" + ", ".join(f"{n} {o:g}->{w:g}" for (o, w), n in changes.items()) + ")" if changes else ""))
        if early:
            text += (f"; {early} log(s) end before the horizon (the old detectors ended them on a completion the "
                     "current ones do not confirm: scored on the logged steps, a lower bound)")
        old = self.results["rescore"]["old_overall"]
        return text + f"; overall {old:.1f} -> {self.results['aggregate']['overall']:.1f}"


def rescore(source: Source, *, show_progress: bool = False) -> Rescored:
    """Replay every episode of ``source`` under the current detectors (no rendering: it does not touch the
    physics) and build the results of the current protocol version."""
    from slim_envs.env import make   # local: MuJoCo only for a replay
    old_proto = source.results.get("protocol") or {}
    for field in ("tasks", "conditions", "trials"):
        if field not in old_proto:
            raise ValueError(f"the results of {source.name!r} declare no protocol.{field}; cannot re-score them")
    if old_proto.get("split", "test") != "test":
        raise ValueError(f"the results of {source.name!r} are of the {old_proto.get('split')!r} split; only test "
                         "results go on the board")
    start = time.perf_counter()
    envs: dict = {}
    records, logs = [], {}
    try:
        for rec in progress_bar(source.records, unit="ep", desc="rescore", disable=not show_progress):
            cell = (rec["task"], rec["condition"])
            if cell not in envs:
                envs[cell] = make(rec["task"], rec["condition"], rec["trial"], render=False)
            new, executed = replay_record(envs[cell], rec)
            records.append(new)
            logs[(rec["task"], rec["condition"], rec["trial"])] = executed
    finally:
        for env in envs.values():
            env.close()
    proto = protocol_block(old_proto["tasks"], old_proto["conditions"], old_proto["trials"],
                           replan=old_proto.get("replan"), render_mode=old_proto.get("render_mode", "fast"),
                           image_size=old_proto.get("image_size", 224))
    records = sort_records(records)
    old_agg = source.results.get("aggregate") or {}
    results = {"protocol": proto, "policy": source.results.get("policy"), "per_episode": records,
               "aggregate": aggregate(records),
               "rescore": {"from": source.name, "from_protocol_version": old_proto.get("version"),
                           "from_package": old_proto.get("package"), "old_overall": old_agg.get("overall", 0.0)},
               "run": {"rescored": True, "wall_time_s": round(time.perf_counter() - start, 2),
                       "original_run": source.results.get("run")}}
    return Rescored(results, logs)


def write(rescored: Rescored, out: Path) -> Path:
    """Write results.json, the (possibly cut) action logs and RESCORE.md into ``out``; returns results.json."""
    out.mkdir(parents=True, exist_ok=True)
    for rec in rescored.results["per_episode"]:
        key = (rec["task"], rec["condition"], rec["trial"])
        rel = Path("actions") / key[0] / key[1] / f"{key[2]:03d}.npy"
        path = out / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npy")
        np.save(tmp, np.ascontiguousarray(rescored.logs[key], np.float32))
        os.replace(tmp, path)
        rec["actions_path"] = str(rel)
    target = out / "results.json"
    tmp = target.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(rescored.results, indent=1) + "\n")
    os.replace(tmp, target)
    (out / RESCORE_NOTE).write_text(note(rescored))
    return target


def write_in_place(rescored: Rescored, folder: Path) -> Path:
    """Re-score a results folder where it is: its results.json moves to results.protocol-v<N>.json (kept
    beside the new one) and the new results and logs take its place."""
    old_version = rescored.results["rescore"]["from_protocol_version"]
    kept = folder / f"results.protocol-v{old_version}.json"
    if kept.exists():
        raise ValueError(f"{kept} exists already: {folder} was re-scored before; restore its results.json "
                              "from it (or git) first")
    shutil.copyfile(folder / "results.json", kept)
    return write(rescored, folder)


def note(rescored: Rescored) -> str:
    """RESCORE.md: what was re-scored, the changes, and every episode's old and new score."""
    r = rescored.results
    lines = [f"# {r['rescore']['from']}: re-scored under protocol v{protocol.PROTOCOL_VERSION}", "",
             f"From protocol v{r['rescore']['from_protocol_version']} results, by replaying every episode's action log "
             "(`slim-envs leaderboard rescore`); nothing was re-run or retrained.", "",
             rescored.summary() + ".", "", markdown_table(r["aggregate"]), "",
             "| episode | old score | new score | old steps | new steps | failure | note |", "|---|---|---|---|---|---|---|"]
    for rec in r["per_episode"]:
        old = rec["rescored"]
        flag = "log ends early (lower bound)" if old["log_ends_early"] else (
            "changed" if float(old["old_score"]) != float(rec["score"]) else "")
        lines.append(f"| {rec['task']}/{rec['condition']}/{rec['trial']} | {float(old['old_score']):g} | "
                     f"{float(rec['score']):g} | {old['old_steps']} | {rec['steps']} | {rec['failure']} | {flag} |")
    return "\n".join(lines) + "\n"
