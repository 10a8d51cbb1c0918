"""Replay of a stored entry's action logs in the simulator, episode by episode.

The runner executes each policy chunk open-loop and records every executed action, so resetting the
trial and stepping the flat log reproduces the episode bit for bit: the same score, milestones, steps and
final MuJoCo state digest. Rendering does not touch the physics, so replays run without it (fast).
"""
from __future__ import annotations

import dataclasses
import sys

from slim_envs.leaderboard import storage


@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    key: tuple[str, str, int]
    mismatches: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.mismatches

    def as_dict(self) -> dict:
        return {"episode": "/".join(map(str, self.key)), "ok": self.ok, "mismatches": list(self.mismatches)}


@dataclasses.dataclass(frozen=True)
class Report:
    entry_id: int
    episodes: list[EpisodeResult]
    caveats: list[str]          # why a mismatch may not mean tampering (other assets or code)

    @property
    def failed(self) -> list[EpisodeResult]:
        return [e for e in self.episodes if not e.ok]

    @property
    def ok(self) -> bool:
        return not self.failed

    def text(self) -> str:
        lines = [f"entry {self.entry_id}: replayed {len(self.episodes)} episode(s); "
                 + ("every one matches its record" if self.ok else f"{len(self.failed)} do NOT match")]
        for ep in self.failed:
            lines.append(f"  {'/'.join(map(str, ep.key))}: " + "; ".join(ep.mismatches))
        lines += [f"  note: {c}" for c in self.caveats]
        return "\n".join(lines)


def replay_episode(env, rec: dict) -> EpisodeResult:
    """Reset the trial, step the recorded actions, and compare with the stored record."""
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
    if rec["final_state_digest"] != got["final_state_digest"]:
        problems.append(f"final_state_digest recorded {rec['final_state_digest'][:12]}, replay gives "
                        f"{got['final_state_digest'][:12]}")
    return EpisodeResult(key, tuple(problems))


def _caveats(entry: storage.Entry) -> list[str]:
    import importlib.metadata

    from slim_envs.assets_gen import assets_digest
    from slim_envs.evaluation.provenance import package_digest
    out = []
    if entry.assets_sha256 != assets_digest():
        out.append("the entry was produced on other assets than the current ones; mismatches may come from that")
    if entry.package_sha256 != package_digest():
        out.append("the benchmark's source has changed since the entry was produced (package sha256 differs); "
                   "a mismatch may come from a changed simulator")
    if entry.mujoco_version != importlib.metadata.version("mujoco"):
        out.append(f"the entry ran on MuJoCo {entry.mujoco_version}, this replay on "
                   f"{importlib.metadata.version('mujoco')}")
    return out


def verify_entry(engine, ident, *, show_progress: bool = False, record: bool = True) -> Report:
    """Replay every episode of an entry; stores the outcome (shown on the board) unless ``record`` is off."""
    from tqdm import tqdm

    from slim_envs.env import make
    from slim_envs.evaluation.provenance import package_digest
    entry = storage.get_entry(engine, ident)
    if not entry.has_action_logs:
        raise ValueError(f"entry {entry.id} ({entry.name!r}) has no action logs to replay; evaluate with "
                         "`slim-envs eval --record-actions` and submit that results file")
    records = storage.episode_records(engine, entry.id)
    envs: dict = {}
    results = []
    try:
        for rec in tqdm(records, unit="ep", desc="verify", disable=not show_progress, file=sys.stderr):
            cell = (rec["task"], rec["condition"])
            if cell not in envs:
                envs[cell] = make(rec["task"], rec["condition"], rec["trial"], render=False)
            results.append(replay_episode(envs[cell], rec))
    finally:
        for env in envs.values():
            env.close()
    report = Report(entry.id, results, _caveats(entry))
    if record:
        storage.record_verification(engine, entry.id, ok=report.ok, checked=len(results),
                                    mismatches=len(report.failed), package_sha256=package_digest(),
                                    report=[r.as_dict() for r in results if not r.ok])
    return report
