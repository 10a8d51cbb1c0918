"""Reference entries committed under ``leaderboard/submissions/<name>/results.json``.

A fresh clone has no database (it is git-ignored), so the default board seeds itself with these entries
the first time it is opened with no entry of the current protocol version (empty, or made by an older
slim-envs); they go through the same validation as any submission. An installed package carries them
(results, notes and action logs) inside itself; ``$SLIM_REFERENCES_DIR`` names another folder of them
(``slim_envs.locations.references_dir``).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import sqlalchemy as sa

from slim_envs import protocol
from slim_envs.locations import references_dir
from slim_envs.leaderboard.schema import submissions
from slim_envs.leaderboard.storage import DuplicateSubmission, insert_submission
from slim_envs.leaderboard.validate import load_results, validate_results

#: the reference entries of this installation (None: it has none); kept for the tests that read them
SUBMISSIONS_DIR = references_dir()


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
