"""Replay of a stored entry's action logs in the simulator, episode by episode.

The runner executes each policy chunk open-loop and records every executed action, so resetting the
trial and stepping the flat log reproduces the episode bit for bit: the same score, milestones, steps and
final MuJoCo state digest. Rendering does not touch the physics, so replays run without it (fast).

Each episode, and the entry as a whole (its worst episode), gets one of three verdicts:

- ``identical``: every recorded field, the final-state digest included, is reproduced bit for bit;
- ``same outcome``: score, milestones and steps are reproduced and the final positions (``final_qpos``)
  agree within ``STATE_TOLERANCE``, but not the bits;
- ``diverged``: anything else.

A report that is not ``identical`` names the likely cause: the benchmark's source, the pinned package
versions, the assets, or, when those all agree, only the machine (its fingerprint is compared).
"""
from __future__ import annotations

import dataclasses
import json

from slim_envs.leaderboard import storage
from slim_envs.assets_gen import assets_digest
from slim_envs.evaluation.provenance import machine_fingerprint, package_digest, package_version
from slim_envs.parallel import execute
from slim_envs.progress import progress_bar


IDENTICAL, SAME_OUTCOME, DIVERGED = "identical", "same outcome", "diverged"
VERDICTS = (IDENTICAL, SAME_OUTCOME, DIVERGED)   # from best to worst
STATE_TOLERANCE = 1e-3   # m or rad: largest final qpos difference that still counts as the same outcome


@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    key: tuple[str, str, int]
    mismatches: tuple[str, ...]
    verdict: str = IDENTICAL

    @property
    def ok(self) -> bool:
        return not self.mismatches

    def as_dict(self) -> dict:
        return {"episode": "/".join(map(str, self.key)), "ok": self.ok, "verdict": self.verdict,
                "mismatches": list(self.mismatches)}


@dataclasses.dataclass(frozen=True)
class Report:
    entry_id: int
    episodes: list[EpisodeResult]
    caveats: list[str]          # what differs between the entry's run and this replay (the likely causes)
    label: str | None = None    # how the text names what was replayed (default: "entry <id>")

    @property
    def failed(self) -> list[EpisodeResult]:
        return [e for e in self.episodes if not e.ok]

    @property
    def ok(self) -> bool:
        return not self.failed

    @property
    def verdict(self) -> str:
        """The entry's verdict: its worst episode's."""
        return max((e.verdict for e in self.episodes), key=VERDICTS.index, default=IDENTICAL)

    def text(self) -> str:
        counts = {v: sum(e.verdict == v for e in self.episodes) for v in VERDICTS}
        summary = {IDENTICAL: "every one matches its record bit for bit",
                   SAME_OUTCOME: (f"verdict: same outcome ({counts[IDENTICAL]} identical, {counts[SAME_OUTCOME]} "
                                  f"with equal scores, milestones and steps and final positions within "
                                  f"{STATE_TOLERANCE:g}, but other bits)"),
                   DIVERGED: (f"verdict: diverged ({counts[DIVERGED]} episode(s) do NOT match; "
                              f"{counts[IDENTICAL]} identical, {counts[SAME_OUTCOME]} same outcome)")}[self.verdict]
        lines = [f"{self.label or f'entry {self.entry_id}'}: replayed {len(self.episodes)} episode(s); {summary}"]
        for ep in self.failed:
            lines.append(f"  {'/'.join(map(str, ep.key))} [{ep.verdict}]: " + "; ".join(ep.mismatches))
        if not self.ok:
            lines += [f"  likely cause: {c}" for c in self.caveats] or [
                "  likely cause: none found (same source, packages, assets and machine): the entry's records "
                "do not come from these action logs"]
        return "\n".join(lines)


def replay_episode(env, rec: dict, final_qpos=None) -> EpisodeResult:
    """Reset the trial, step the recorded actions, and compare with the stored record (``final_qpos``: the
    recorded final positions, when the results file has them)."""
    key = (rec["task"], rec["condition"], rec["trial"])
    actions = rec["actions"]
    env.set_trial(rec["trial"])
    ts = env.reset()
    problems = []
    for n, action in enumerate(actions):
        if ts.last():
            problems.append(f"the episode ended after {n} steps but the log holds {len(actions)} actions")
            break
        ts = env.step(action)
    got = env.episode_summary()
    expected_score = 0.0 if rec["error"] else got["score"]
    if float(rec["score"]) != expected_score:
        problems.append(f"score recorded {rec['score']:g}, replay gives {expected_score:g}")
    if rec["milestones"] != got["milestones"]:
        problems.append(f"milestones recorded {rec['milestones']}, replay gives {got['milestones']}")
    if rec["steps"] != got["steps"]:
        problems.append(f"steps recorded {rec['steps']}, replay gives {got['steps']}")
    if rec["layout_digest"] != got["layout_digest"]:
        problems.append(f"layout_digest recorded {rec['layout_digest'][:12]}, replay gives {got['layout_digest'][:12]}")
    outcome_differs = bool(problems)
    if rec["final_state_digest"] != got["final_state_digest"]:
        problems.append(f"final_state_digest recorded {rec['final_state_digest'][:12]}, replay gives "
                        f"{got['final_state_digest'][:12]}")
    if not problems:
        return EpisodeResult(key, (), IDENTICAL)
    if outcome_differs or final_qpos is None or len(final_qpos) != len(got["final_qpos"]):
        if not outcome_differs:
            problems.append("the results file records no final positions to compare within tolerance")
        return EpisodeResult(key, tuple(problems), DIVERGED)
    gap = max(abs(float(a) - float(b)) for a, b in zip(final_qpos, got["final_qpos"]))
    if gap <= STATE_TOLERANCE:
        problems.append(f"final positions within {gap:.2g} of the record")
        return EpisodeResult(key, tuple(problems), SAME_OUTCOME)
    problems.append(f"final positions differ by up to {gap:.2g} (tolerance {STATE_TOLERANCE:g})")
    return EpisodeResult(key, tuple(problems), DIVERGED)


def _caveats(package_sha256: str, assets_sha256: str, protocol_block: dict) -> list[str]:
    """What differs between the run that made the entry and this replay, most likely cause first."""
    out = []
    if package_sha256 != package_digest():
        out.append("the benchmark's source differs from the entry's (package sha256); a changed simulator "
                   "changes episodes")
    recorded = protocol_block.get("versions") or {}
    for dist, key in (("mujoco", "mujoco"), ("dm-control", "dm_control"), ("numpy", "numpy")):
        if recorded.get(key) and recorded.get(key) != package_version(dist):
            out.append(f"package versions differ: the entry ran on {dist} {recorded.get(key)}, this replay on "
                       f"{package_version(dist)}")
    if assets_sha256 != assets_digest():
        out.append("the entry was produced on other assets than the current ones")
    if not out:
        theirs, ours = protocol_block.get("machine"), machine_fingerprint()
        if not theirs:
            out.append("only the machine can differ (same source, packages and assets; the entry records no "
                       "machine fingerprint)")
        else:
            keys = [k for k in ("cpu", "cpu_vendor", "arch", "blas", "blas_coretype", "numpy_simd_found")
                    if theirs.get(k) != ours.get(k)]
            if keys:
                out.append("only the machine differs (same source, packages and assets): "
                           + ", ".join(f"{k} {theirs.get(k)!r} vs {ours.get(k)!r}" for k in keys))
    return out


def _recorded_final_qpos(results: dict) -> tuple[dict, dict]:
    """(final_qpos by episode key, the protocol block) from an entry's results file."""
    qpos = {(r.get("task"), r.get("condition"), r.get("trial")): r.get("final_qpos")
            for r in results.get("per_episode", []) if isinstance(r, dict)}
    return qpos, results.get("protocol") or {}


# ---------------------------------------------------------------------------- replay workers
_REPLAY: dict = {}


def _replay_init() -> None:
    _REPLAY.clear()
    _REPLAY["envs"] = {}


def _replay_close() -> None:
    for env in _REPLAY.get("envs", {}).values():
        env.close()
    _REPLAY.clear()


def _replay_one(item: tuple[dict, list | None]) -> EpisodeResult:
    """One episode replayed in this worker (environments are kept per cell: building one is the slow part)."""
    from slim_envs.env import make   # local: MuJoCo only for a replay
    rec, final_qpos = item
    envs = _REPLAY["envs"]
    cell = (rec["task"], rec["condition"])
    if cell not in envs:
        envs[cell] = make(rec["task"], rec["condition"], rec["trial"], render=False)
    return replay_episode(envs[cell], rec, final_qpos)


def replay_records(records: list[dict], final_qpos: dict, *, workers: int = 1,
                   show_progress: bool = False) -> list[EpisodeResult]:
    """Replay every record (each with its ``actions``), on ``workers`` processes; results in record order.
    Each episode depends only on its record, so the verdicts are the same whatever the worker count."""
    items = [(rec, final_qpos.get((rec["task"], rec["condition"], rec["trial"]))) for rec in records]
    by_key = {}
    bar = progress_bar(total=len(items), unit="ep", desc="verify", disable=not show_progress)
    for result in execute(_replay_init, (), _replay_one, items, workers=workers, close=_replay_close):
        by_key[result.key] = result
        bar.update(1)
    bar.close()
    return [by_key[(r["task"], r["condition"], r["trial"])] for r in records]


def verify_entry(engine, ident, *, show_progress: bool = False, record: bool = True, workers: int = 1) -> Report:
    """Replay every episode of an entry; stores the outcome (the board ranks only entries whose latest
    verification matched) unless ``record`` is off."""
    entry = storage.get_entry(engine, ident)
    if not entry.has_action_logs:
        raise ValueError(f"entry {entry.id} ({entry.name!r}) has no action logs to replay; evaluate with "
                         "`slim-envs eval --record-actions` and submit that results file")
    records = storage.episode_records(engine, entry.id)
    final_qpos, protocol_block = _recorded_final_qpos(json.loads(storage.results_json(engine, entry.id)))
    results = replay_records(records, final_qpos, workers=workers, show_progress=show_progress)
    report = Report(entry.id, results, _caveats(entry.package_sha256, entry.assets_sha256, protocol_block))
    if record:
        record_report(engine, report)
    return report


def record_report(engine, report: "Report") -> None:
    """Store a verification outcome on the board (what ranks or un-ranks the entry)."""
    storage.record_verification(engine, report.entry_id, ok=report.verdict != DIVERGED,
                                checked=len(report.episodes), mismatches=len(report.failed),
                                package_sha256=package_digest(),
                                report=[r.as_dict() for r in report.episodes if not r.ok])
