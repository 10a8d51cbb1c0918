"""Reference entries committed under ``leaderboard/submissions/<name>/results.json``.

A fresh clone has no database (it is git-ignored), so the default board seeds itself with these entries
the first time it is opened with no entry of the current protocol version (empty, or made by an older
slim-envs); they go through the same validation as any submission. An installed package carries them
(results, notes and action logs) inside itself; ``$SLIM_REFERENCES_DIR`` names another folder of them
(``slim_envs.locations.references_dir``).

The board ranks only replayed entries, and replaying every reference (minutes of simulation) on every
fresh clone would make the first `leaderboard show` slow. So each reference folder carries the outcome of
its own replay, ``verification.json`` (written by ``leaderboard verify --references``, committed with the
entry): the verdict, the content hash of the results it replayed, and the package, assets and machine it
ran on. Opening the default board records that outcome for the entry of the same content (and for no
other: a changed results file no longer matches the hash and waits for a verify of its own).
"""
from __future__ import annotations

import datetime as dt
import json
import sys
from pathlib import Path

import sqlalchemy as sa

from slim_envs import protocol
from slim_envs.locations import references_dir
from slim_envs.leaderboard.schema import submissions
from slim_envs.leaderboard import action_logs as logs_io
from slim_envs.leaderboard.storage import DuplicateSubmission, entry_ids_by_content, insert_submission, \
    record_verification
from slim_envs.leaderboard.validate import load_results, validate_results

#: the reference entries of this installation (None: it has none); kept for the tests that read them
SUBMISSIONS_DIR = references_dir()
VERIFICATION_NAME = "verification.json"


def reference_dirs() -> list[Path]:
    """The reference folders, the ranked grid's first (by name), then the extended grid's (by name): an
    extended reference added later does not renumber the ranked ones."""
    root = references_dir()
    if root is None:
        return []
    return sorted((p.parent for p in root.glob("*/results.json")),
                  key=lambda d: (_grid(d) != "v1", d.name))


def _grid(folder: Path) -> str:
    """The grid a reference's results say they cover (older results, without the field, are v1's)."""
    try:
        proto = json.loads((folder / "results.json").read_text()).get("protocol", {})
    except (OSError, ValueError):
        return "v1"   # an unreadable one is reported by seed_references, in its place
    return proto.get("grid", "v1") if isinstance(proto, dict) else "v1"


def seed_references(engine: sa.Engine) -> int:
    """Insert every committed reference entry into a board that holds no entry of the current protocol
    version; returns how many were stored."""
    with engine.connect() as conn:
        if conn.execute(sa.select(sa.func.count()).select_from(submissions).where(
                submissions.c.protocol_version == protocol.PROTOCOL_VERSION)).scalar():
            return 0
    stored = 0
    for folder in reference_dirs():
        try:
            results, results_dir = load_results(str(folder))
            sub = validate_results(results, results_dir)
            notes = (folder / "NOTES.txt").read_text().strip() if (folder / "NOTES.txt").exists() else ""
            insert_submission(engine, sub, name=folder.name, notes=notes or "reference entry")
            stored += 1
        except (ValueError, DuplicateSubmission) as exc:   # a stale reference must not break the board
            print(f"leaderboard: reference {folder.name} not loaded: {exc}", file=sys.stderr)
    return stored


def verify_reference(folder: Path, *, workers: int = 1, show_progress: bool = False):
    """Replay a reference folder's episodes from its action logs and write its ``verification.json``;
    returns the verify Report."""
    from slim_envs.assets_gen import assets_digest   # local: the replay stack only for a replay
    from slim_envs.evaluation.provenance import machine_fingerprint, package_digest   # local: replay only
    from slim_envs.leaderboard.verify import (  # local: verify imports storage, which imports this module's peers
        DIVERGED, Report, _caveats, _recorded_final_qpos, replay_records)
    folder = Path(folder)
    results, results_dir = load_results(str(folder))
    sub = validate_results(results, results_dir)
    if sub.action_logs is None:
        raise ValueError(f"reference {folder.name} has no action logs to replay")
    records = [dict(rec, actions=logs_io.from_bytes(sub.action_logs[(rec["task"], rec["condition"], rec["trial"])]))
               for rec in sub.episodes]
    final_qpos, proto = _recorded_final_qpos(results)
    episodes = replay_records(records, final_qpos, workers=workers, show_progress=show_progress)
    report = Report(0, episodes, _caveats(proto["package"]["source_sha256"], proto["assets_sha256"], proto),
                    label=f"reference {folder.name}")
    outcome = {"content_sha256": sub.content_sha256, "verdict": report.verdict, "ok": report.verdict != DIVERGED,
               "episodes_checked": len(episodes), "mismatches": len(report.failed),
               "verified_at": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
               "package_sha256": package_digest(), "assets_sha256": assets_digest(), "machine": machine_fingerprint(),
               "report": [e.as_dict() for e in report.failed]}
    tmp = folder / (VERIFICATION_NAME + ".tmp")
    tmp.write_text(json.dumps(outcome, indent=1) + "\n")
    tmp.replace(folder / VERIFICATION_NAME)
    return report


def record_reference_verifications(engine: sa.Engine) -> int:
    """Record every reference's committed replay outcome for the board entry of the same content that has
    no verification yet; returns how many were recorded. Cheap: it reads small JSON files, replays nothing."""
    by_content = None
    recorded = 0
    folder = references_dir()
    for path in sorted(folder.glob(f"*/{VERIFICATION_NAME}")) if folder is not None else []:   # cheap: no results read
        try:
            outcome = json.loads(path.read_text())
            content = outcome["content_sha256"]
            ok, checked, mismatches = bool(outcome["ok"]), int(outcome["episodes_checked"]), int(outcome["mismatches"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"leaderboard: {path} not read: {exc}", file=sys.stderr)
            continue
        if by_content is None:
            by_content = entry_ids_by_content(engine)
        entry_id, has_one = by_content.get(content, (None, True))
        if entry_id is None or has_one:
            continue
        record_verification(engine, entry_id, ok=ok, checked=checked, mismatches=mismatches,
                            package_sha256=str(outcome.get("package_sha256", "")),
                            report=outcome.get("report") or [], verified_at=outcome.get("verified_at"))
        recorded += 1
    return recorded
