"""Reading and writing board entries. A submission is stored in one transaction (entry, every episode,
every action log) or not at all."""
from __future__ import annotations

import dataclasses
import datetime as dt
import json

import sqlalchemy as sa
from sqlalchemy.exc import IntegrityError

from slim_envs import protocol
from slim_envs.leaderboard import action_logs as logs_io
from slim_envs.leaderboard.db import with_retry
from slim_envs.leaderboard.grid import Grid
from slim_envs.leaderboard.schema import action_logs, episodes, submissions, verifications
from slim_envs.leaderboard.validate import Submission


class DuplicateSubmission(ValueError):
    pass


@dataclasses.dataclass
class Entry:
    """A stored submission with its episode scores (what the board, compare and render need)."""
    id: int
    name: str
    notes: str
    policy_spec: str
    uses_privileged: bool
    partial: bool
    assets_match: bool
    deviations: list[str]
    grid: Grid
    model_size_m: float | None
    latency_ms: float | None
    submitted_at: str
    has_action_logs: bool
    package_sha256: str
    assets_sha256: str
    mujoco_version: str
    scores: dict            # {(task, condition, trial): score}
    errored: int
    verified: bool | None   # the latest verify: True (replayed and matched), False (diverged), None (never)
    protocol_version: int = protocol.PROTOCOL_VERSION
    content_sha256: str = ""   # of the results file (validate.content_sha256): finds the run it came from
    verification_note: str = ""   # what the latest failed verify found (empty unless verified is False)

    @property
    def complete(self) -> bool:
        """A candidate for the ranked board: the whole ranked grid of the current version, on the current
        assets, every episode with an action log (replayable by verify: without logs any score could have
        been typed in, aggregate and all)."""
        return (not self.partial and self.assets_match and self.has_action_logs and self.grid.kind == "v1"
                and self.protocol_version == protocol.PROTOCOL_VERSION)

    @property
    def ranked(self) -> bool:
        """On the ranked board: complete, and its episodes were replayed from their action logs and matched
        (verified at submit or by a recorded ``leaderboard verify``, the latest of which decides)."""
        return self.complete and self.verified is True

    @property
    def extended(self) -> bool:
        """An entry of the extended grid: shown in its own section with its own columns, never ranked."""
        return self.grid.kind == "extended"


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def model_size_of(policy: dict) -> float | None:
    """Millions of parameters the policy reports in its metadata (``parameters``, an int), to 3 decimals;
    None when it reports none. ``submit --model-size-m`` overrides it."""
    n = policy.get("parameters")
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        return None
    return round(n / 1e6, 3)


def _submission_row(sub: Submission, name, notes, model_size_m, latency_ms) -> dict:
    proto, policy = sub.results["protocol"], sub.results["policy"]
    if model_size_m is None:
        model_size_m = model_size_of(policy)
    return dict(
        name=name, notes=notes or "", policy_spec=str(policy.get("spec", "")),
        policy_json=json.dumps(policy, sort_keys=True), uses_privileged=sub.uses_privileged,
        protocol_version=proto["version"], grid_tasks=json.dumps(list(sub.grid.tasks)),
        grid_conditions=json.dumps(list(sub.grid.conditions)), grid_trials=sub.grid.trials,
        partial=sub.partial, assets_match=sub.assets_match, deviations=json.dumps(sub.deviations),
        assets_sha256=proto["assets_sha256"], package_sha256=proto["package"]["source_sha256"],
        package_version=proto["package"].get("version"), mujoco_version=str(proto["versions"]["mujoco"]),
        model_size_m=model_size_m, latency_ms=latency_ms, content_sha256=sub.content_sha256,
        results_json=json.dumps(sub.results, sort_keys=True), submitted_at=_now(),
        has_action_logs=sub.action_logs is not None)


def _episode_row(entry_id: int, rec: dict) -> dict:
    return dict(submission_id=entry_id, task=rec["task"], condition=rec["condition"], trial=rec["trial"],
                seed=str(rec["seed"]), perturbation_seed=str(rec["perturbation_seed"]),
                policy_seed=str(rec["policy_seed"]), score=float(rec["score"]),
                milestones_json=json.dumps(rec["milestones"], sort_keys=True), steps=rec["steps"],
                error=rec["error"], layout_digest=rec["layout_digest"],
                final_state_digest=rec["final_state_digest"], wall_time_s=rec.get("wall_time_s"))


def _duplicate_of(conn, content_sha256: str):
    return conn.execute(sa.select(submissions.c.id, submissions.c.name)
                        .where(submissions.c.content_sha256 == content_sha256)).first()


def _duplicate_error(row) -> DuplicateSubmission:
    return DuplicateSubmission(f"an identical submission is already on the board as entry {row.id} "
                               f"({row.name!r}); nothing stored")


def insert_submission(engine, sub: Submission, *, name: str, notes: str = "", model_size_m: float | None = None,
                      latency_ms: float | None = None) -> int:
    """Store a validated submission; returns its entry id. Raises DuplicateSubmission for known content."""
    def transaction() -> int:
        with engine.begin() as conn:
            dup = _duplicate_of(conn, sub.content_sha256)
            if dup is not None:
                raise _duplicate_error(dup)
            entry_id = conn.execute(submissions.insert().values(
                **_submission_row(sub, name, notes, model_size_m, latency_ms))).inserted_primary_key[0]
            conn.execute(episodes.insert(), [_episode_row(entry_id, r) for r in sub.episodes])
            if sub.action_logs is not None:
                conn.execute(action_logs.insert(), [
                    dict(submission_id=entry_id, task=t, condition=c, trial=i, actions_npy=blob,
                         sha256=logs_io.sha256(blob)) for (t, c, i), blob in sub.action_logs.items()])
            return int(entry_id)
    try:
        return with_retry(transaction)
    except IntegrityError:
        # Another process stored the same content between our check and our insert (PostgreSQL).
        with engine.connect() as conn:
            dup = _duplicate_of(conn, sub.content_sha256)
        if dup is None:
            raise
        raise _duplicate_error(dup) from None


def failure_note(checked: int, mismatches: int, report_json: str) -> str:
    """One line on what a failed verification found: how many episodes and the first one's mismatch."""
    try:
        first = next(iter(json.loads(report_json)), None)
    except ValueError:
        first = None
    note = f"verify replayed {checked} episode(s) and {mismatches} did not match their records"
    if isinstance(first, dict) and first.get("mismatches"):
        note += f" (first: {first.get('episode')}: {first['mismatches'][0]})"
    return note


def _entry(row, scores: dict, errored: int, verified, note: str = "") -> Entry:
    deviations = json.loads(row.deviations)
    if row.protocol_version != protocol.PROTOCOL_VERSION:   # stored by an older slim-envs
        deviations.append(f"protocol version {row.protocol_version}: its episodes are not comparable with "
                          f"version {protocol.PROTOCOL_VERSION}'s")
    return Entry(id=row.id, name=row.name, notes=row.notes, policy_spec=row.policy_spec,
                 uses_privileged=bool(row.uses_privileged), partial=bool(row.partial),
                 assets_match=bool(row.assets_match), deviations=deviations,
                 protocol_version=int(row.protocol_version),
                 grid=Grid(tuple(json.loads(row.grid_tasks)), tuple(json.loads(row.grid_conditions)),
                           row.grid_trials),
                 model_size_m=row.model_size_m, latency_ms=row.latency_ms, submitted_at=row.submitted_at,
                 has_action_logs=bool(row.has_action_logs), package_sha256=row.package_sha256,
                 assets_sha256=row.assets_sha256, mujoco_version=row.mujoco_version, scores=scores,
                 errored=errored, verified=verified, content_sha256=row.content_sha256, verification_note=note)


def list_entries(engine, ids=None) -> list[Entry]:
    """Every entry (or those of ``ids``) in id order, with scores and the latest verify outcome."""
    cols = [c for c in submissions.c if c.name != "results_json"]
    query = sa.select(*cols).order_by(submissions.c.id)
    ep_query = sa.select(episodes.c.submission_id, episodes.c.task, episodes.c.condition, episodes.c.trial,
                         episodes.c.score, episodes.c.error)
    ver_query = sa.select(verifications.c.submission_id, verifications.c.ok, verifications.c.episodes_checked,
                          verifications.c.mismatches, verifications.c.report_json).order_by(verifications.c.id)
    if ids is not None:
        query = query.where(submissions.c.id.in_(ids))
        ep_query = ep_query.where(episodes.c.submission_id.in_(ids))
        ver_query = ver_query.where(verifications.c.submission_id.in_(ids))
    with engine.connect() as conn:
        rows = conn.execute(query).all()
        eps = conn.execute(ep_query).all()
        latest = {r.submission_id: r for r in conn.execute(ver_query)}   # the last one wins
    scores: dict[int, dict] = {r.id: {} for r in rows}
    errored = {r.id: 0 for r in rows}
    for e in eps:
        scores[e.submission_id][(e.task, e.condition, e.trial)] = e.score
        errored[e.submission_id] += e.error is not None
    out = []
    for r in rows:
        ver = latest.get(r.id)
        verified = None if ver is None else bool(ver.ok)
        note = failure_note(ver.episodes_checked, ver.mismatches, ver.report_json) if verified is False else ""
        out.append(_entry(r, scores[r.id], errored[r.id], verified, note))
    return out


def get_entry(engine, ident) -> Entry:
    """An entry by id (digits) or by name (which must then be unique)."""
    text = str(ident).strip()
    with engine.connect() as conn:
        if text.isdigit():
            ids = [int(text)]
        else:
            ids = [r.id for r in conn.execute(sa.select(submissions.c.id).where(submissions.c.name == text))]
    found = list_entries(engine, ids) if ids else []
    if not found:
        raise ValueError(f"no leaderboard entry {text!r}; `slim-envs leaderboard show` lists the entries")
    if len(found) > 1:
        raise ValueError(f"several entries are named {text!r} (ids {', '.join(str(e.id) for e in found)}); "
                         "give an id")
    return found[0]


def episode_records(engine, entry_id: int, *, actions: bool = True) -> list[dict]:
    """The stored episodes of an entry, with their action logs (None where there are none; always None
    with ``actions=False``, which reads no log)."""
    with engine.connect() as conn:
        eps = conn.execute(sa.select(episodes).where(episodes.c.submission_id == entry_id)
                           .order_by(episodes.c.task, episodes.c.condition, episodes.c.trial)).mappings().all()
        blobs = {(r.task, r.condition, r.trial): (r.actions_npy, r.sha256) for r in conn.execute(
            sa.select(action_logs).where(action_logs.c.submission_id == entry_id))} if actions else {}
    out = []
    for e in eps:
        rec = dict(e)
        rec["milestones"] = json.loads(rec.pop("milestones_json"))
        blob = blobs.get((e["task"], e["condition"], e["trial"]))
        if blob is not None and logs_io.sha256(blob[0]) != blob[1]:
            raise RuntimeError(f"the stored action log of {e['task']}/{e['condition']}/{e['trial']} does not "
                               "match its sha256: the database is damaged")
        rec["actions"] = logs_io.from_bytes(blob[0]) if blob is not None else None
        out.append(rec)
    return out


def results_json(engine, entry_id: int) -> str:
    """The results file an entry was submitted with, as stored."""
    with engine.connect() as conn:
        text = conn.execute(sa.select(submissions.c.results_json).where(submissions.c.id == entry_id)).scalar()
    if text is None:
        raise ValueError(f"no leaderboard entry {entry_id}")
    return text


def record_verification(engine, entry_id: int, *, ok: bool, checked: int, mismatches: int, package_sha256: str,
                        report: list, verified_at: str | None = None) -> None:
    def transaction():
        with engine.begin() as conn:
            conn.execute(verifications.insert().values(
                submission_id=entry_id, verified_at=verified_at or _now(), ok=ok, episodes_checked=checked,
                mismatches=mismatches, package_sha256=package_sha256, report_json=json.dumps(report)))
    with_retry(transaction)


def entry_ids_by_content(engine) -> dict[str, tuple[int, bool]]:
    """content sha256 -> (entry id, whether it has any verification on record)."""
    with engine.connect() as conn:
        checked = {r.submission_id for r in conn.execute(sa.select(verifications.c.submission_id))}
        return {r.content_sha256: (r.id, r.id in checked)
                for r in conn.execute(sa.select(submissions.c.id, submissions.c.content_sha256))}
