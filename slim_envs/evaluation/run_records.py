"""The run's own records, kept by the parent process, so that nothing a policy does to OUT changes them.

A policy is arbitrary code running as the user: it can find ``--out`` (in its parent's command line, say)
and delete or edit ``episodes.jsonl``, ``run.json``, ``.lock`` or the action logs while the grid runs. The
parent holds what each of those files must contain (the bytes it wrote), checks them before every append
and once more before results.json, and puts back whatever was deleted, edited, or replaced by a symlink
(every write goes to a temporary file renamed into place, so a planted symlink is replaced, never
followed). Each repair is announced on stderr and listed in ``results.json``'s ``run.restored``. A lock
file someone replaced is taken again; if another process locked the new one first, the run stops and says
so (two runs would otherwise write into one folder).
"""
from __future__ import annotations

import io
import json
import os
import sys
from pathlib import Path

import numpy as np

from slim_envs.evaluation.run_lock import RunLock

EPISODES_NAME, IDENTITY_NAME = "episodes.jsonl", "run.json"


def _identity_bytes(identity: dict) -> bytes:
    return (json.dumps(identity, indent=1, sort_keys=False) + "\n").encode()


def _replace(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.unlink(missing_ok=True)   # a planted symlink of that name too
    with open(tmp, "xb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _holds(path: Path, data: bytes) -> bool:
    """Whether ``path`` is a regular file (not a symlink) holding exactly ``data``."""
    try:
        if not path.is_file() or path.is_symlink() or path.stat().st_size != len(data):
            return False
        return path.read_bytes() == data
    except OSError:
        return False


class RunRecords:
    """episodes.jsonl, run.json and the action logs of this run, as the parent wrote them."""

    def __init__(self, out: Path, identity: dict, lock: RunLock) -> None:
        self.out, self.lock = Path(out), lock
        self.files: dict[Path, bytes] = {self.out / IDENTITY_NAME: _identity_bytes(identity)}
        episodes = self.out / EPISODES_NAME
        if not episodes.exists() and not episodes.is_symlink():
            _replace(episodes, b"")   # a fresh run's empty log is its own, not a file something removed
        self.files[episodes] = episodes.read_bytes() if episodes.is_file() and not episodes.is_symlink() else b""
        self.logs: dict[Path, bytes] = {}
        self.restored: list[str] = []

    @property
    def episodes_path(self) -> Path:
        return self.out / EPISODES_NAME

    def append(self, rec: dict, actions: np.ndarray | None = None, actions_rel: Path | None = None) -> None:
        """Store one finished episode (and its action log) after checking what is already there."""
        self.check(logs=False)
        if actions is not None:
            buf = io.BytesIO()
            np.save(buf, actions, allow_pickle=False)
            path = self._inside(actions_rel)
            path.parent.mkdir(parents=True, exist_ok=True)
            _replace(path, buf.getvalue())
            self.logs[path] = buf.getvalue()
            rec["actions_path"] = str(actions_rel)
        line = (json.dumps(rec) + "\n").encode()
        path = self.episodes_path
        with open(path, "ab") as log:   # check() just made it a regular file holding our bytes
            log.write(line)
            log.flush()
            os.fsync(log.fileno())
        self.files[path] += line

    def check(self, *, logs: bool = True) -> list[str]:
        """Put back whatever differs from the records (the action logs too unless ``logs`` is off); returns
        what was restored this time."""
        fixed = []
        if not self.out.is_dir() or self.out.is_symlink():
            if self.out.is_symlink():
                self.out.unlink()
            self.out.mkdir(parents=True, exist_ok=True)
            fixed.append(f"{self.out} (the run folder) was removed")
        if self.lock.check():   # raises RunDirectoryBusy if another run took the folder meanwhile
            fixed.append(f"{self.lock.path.name} was removed or replaced; the run holds the folder again")
        for path, data in list(self.files.items()) + (list(self.logs.items()) if logs else []):
            if not _holds(path, data):
                if path.is_symlink():
                    path.unlink()
                path.parent.mkdir(parents=True, exist_ok=True)
                _replace(path, data)
                fixed.append(f"{path.relative_to(self.out)} was deleted or changed")
        for what in fixed:
            print(f"warning: {what} by something other than this run (the policy?); restored from the run's "
                  "own records", file=sys.stderr)
        self.restored.extend(fixed)
        return fixed

    def _inside(self, rel: Path) -> Path:
        """``OUT/rel`` with every folder on the way a real folder of OUT (a symlinked one is replaced)."""
        path = self.out
        for part in Path(rel).parts[:-1]:
            path = path / part
            if path.is_symlink():
                path.unlink()
        return self.out / rel
