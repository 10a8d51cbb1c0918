"""Action logs of a submission: read from the results directory, checked, and kept as .npy bytes.

They are stored in the database as blobs (not copied beside it) so a database file, or a PostgreSQL
server, holds everything ``verify`` needs, and a backup of the database is a backup of the board.
An episode's log is the flat (steps, 7) float32 array of the actions the environment executed; the runner
executes chunks open-loop, so stepping these actions replays the episode exactly.
"""
from __future__ import annotations

import hashlib
import io
from pathlib import Path, PurePosixPath

import numpy as np

from slim_envs.spec import ACTION_DIM


def to_bytes(actions: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(actions, dtype=np.float32), allow_pickle=False)
    return buf.getvalue()


def from_bytes(blob: bytes) -> np.ndarray:
    return np.load(io.BytesIO(blob), allow_pickle=False)


def sha256(blob: bytes) -> str:
    return hashlib.sha256(blob).hexdigest()


def load_for_episode(results_dir: Path, rec: dict, where: str, problems: list[str]) -> bytes | None:
    """The episode's log as canonical .npy bytes, or None with a problem appended."""
    rel = rec.get("actions_path")
    if not isinstance(rel, str) or not rel:
        problems.append(f"{where}: actions_path must be a path relative to the results directory, got {rel!r}")
        return None
    parts = PurePosixPath(rel).parts
    if PurePosixPath(rel).is_absolute() or ".." in parts:
        problems.append(f"{where}: actions_path {rel!r} must stay inside the results directory")
        return None
    path = results_dir / rel
    try:   # a symlink inside the folder must not point out of it (another entry's logs, any file)
        outside = not path.resolve().is_relative_to(Path(results_dir).resolve())
    except OSError:
        outside = True
    if outside:
        problems.append(f"{where}: actions_path {rel!r} leads out of the results directory (a symlink)")
        return None
    try:
        actions = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        problems.append(f"{where}: its action log {rel} is missing")
        return None
    except (OSError, ValueError) as exc:
        problems.append(f"{where}: its action log {rel} cannot be read as .npy ({exc})")
        return None
    if actions.ndim != 2 or actions.shape[1] != ACTION_DIM or actions.shape[0] != rec["steps"]:
        problems.append(f"{where}: its action log {rel} has shape {actions.shape}, expected "
                        f"({rec['steps']}, {ACTION_DIM}) for an episode of {rec['steps']} steps")
        return None
    if not np.issubdtype(actions.dtype, np.floating) or not np.isfinite(actions).all():
        problems.append(f"{where}: its action log {rel} holds non-finite or non-float values")
        return None
    return to_bytes(actions)


def load_all(results_dir: Path | None, records: list[dict], problems: list[str]) -> dict | None:
    """{(task, condition, trial): npy bytes} when the episodes carry action logs, None when none do.
    A submission with logs for only some episodes is rejected: verify must be able to replay all."""
    with_logs = [r for r in records if r.get("actions_path")]
    if not with_logs:
        return None
    if len(with_logs) != len(records):
        problems.append(f"{len(with_logs)} of {len(records)} episodes carry an action log; either all or none must")
        return None
    if results_dir is None:
        problems.append("the episodes carry action logs but no results directory was given to read them from")
        return None
    logs = {}
    for rec in records:
        key = (rec["task"], rec["condition"], rec["trial"])
        blob = load_for_episode(results_dir, rec, "episode " + "/".join(map(str, key)), problems)
        if blob is not None:
            logs[key] = blob
    return logs
