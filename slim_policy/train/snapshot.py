"""A long run's resumable snapshot, small enough to commit: `slim-policy snapshot RUN --to DIR`.

A run that takes several days lives outside the work tree and can be lost with its machine. At the end of
each working stretch, ``snapshot`` copies into DIR (e.g. leaderboard/candidates/<run>/) the run's newest
training checkpoint with its optimiser and RNG state, its run.json, norm stats, metrics, learning curves
and the val points' per-episode records (``val/step_N/episodes.jsonl``), and writes DIR/SNAPSHOT.json (step, sha256 of every file). On a fresh machine,
``slim-policy train <the run's own arguments> --resume-from DIR`` seeds an empty --out from it and
resumes: the steps that follow are the ones the lost run would have taken.

The run's identity names its data and --init by absolute path, which differ on another machine; a resume
accepts other paths when they hold the same thing: the same demo files by name (and the same window
count, which stays in the identity) and an --init whose weights have the recorded sha256.
"""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from slim_policy.checkpoint import CHECKPOINTS_DIR
from slim_policy.train.options import DATA_FIELDS, file_sha256
from slim_policy.train.state import latest_training_checkpoint
from slim_policy.train.val_curve import VAL_DIR

FORMAT = "slim-train-snapshot/1"
SNAPSHOT_JSON = "SNAPSHOT.json"
RUN_FILES = ("run.json", "norm_stats.json", "metrics.jsonl", "val_curve.json", "val_curve.png",
             "val_progress.json", "loss.png")
# Each val point's per-episode records (a few hundred KB): without them a resumed run cannot pair its next
# point with the earlier ones (slim_policy.train.val_curve), and re-scoring needs checkpoints that are gone.
VAL_POINT_FILES = ("episodes.jsonl", "results.json", "run.json")


def snapshot(run: Path, to: Path) -> dict:
    """Copy ``run``'s newest training checkpoint and records into ``to`` (replacing an older snapshot there)."""
    checkpoint = latest_training_checkpoint(run)
    if checkpoint is None:
        raise FileNotFoundError(f"{run} holds no training checkpoint to snapshot")
    if (to / SNAPSHOT_JSON).is_file():
        old = json.loads((to / SNAPSHOT_JSON).read_text())
        recorded = json.loads((run / "run.json").read_text())["identity"]
        if old.get("identity") != recorded and not _same_run_after_data_change(old.get("identity"), run):
            raise ValueError(f"{to} holds a snapshot of another run; choose another --to")
    elif to.exists() and any(p for p in to.iterdir() if p.name not in ("README.md",)):
        raise ValueError(f"{to} exists and holds files that are not a snapshot; choose another --to")
    to.mkdir(parents=True, exist_ok=True)
    staged = to / ".partial"
    shutil.rmtree(staged, ignore_errors=True)
    shutil.copytree(checkpoint, staged / CHECKPOINTS_DIR / checkpoint.name)
    for name in RUN_FILES:
        if (run / name).is_file():
            shutil.copy2(run / name, staged / name)
    for point in sorted((run / VAL_DIR).glob("step_*")):
        for name in VAL_POINT_FILES:
            if (point / name).is_file():
                (staged / VAL_DIR / point.name).mkdir(parents=True, exist_ok=True)
                shutil.copy2(point / name, staged / VAL_DIR / point.name / name)
    # Swap in the new snapshot's files; the folder's own README (if any) stays.
    shutil.rmtree(to / CHECKPOINTS_DIR, ignore_errors=True)
    shutil.rmtree(to / VAL_DIR, ignore_errors=True)
    for item in staged.iterdir():
        target = to / item.name
        if target.is_file():
            target.unlink()
        item.rename(target)
    staged.rmdir()
    files = {str(p.relative_to(to)): file_sha256(p) for p in sorted(to.rglob("*"))
             if p.is_file() and p.name not in (SNAPSHOT_JSON, "README.md")}
    step = int(checkpoint.name.split("_", 1)[1])
    record = {"format": FORMAT, "step": step, "checkpoint": f"{CHECKPOINTS_DIR}/{checkpoint.name}",
              "identity": json.loads((to / "run.json").read_text())["identity"], "files": files}
    (to / SNAPSHOT_JSON).write_text(json.dumps(record, indent=1) + "\n")
    return record


def _same_run_after_data_change(old: dict | None, run: Path) -> bool:
    """An older snapshot of ``run`` taken before a recorded data change (``train --data-changed``): the
    identities differ only in the data fields, and the run's data_changes start from the snapshot's data."""
    record = json.loads((run / "run.json").read_text())
    changes = record.get("data_changes", [])
    if not old or not changes:
        return False
    rest = lambda ident: {k: v for k, v in ident.items() if k not in DATA_FIELDS}
    # A change's "from" holds the data fields that changed (and the files); the snapshot's must be those.
    left_old = lambda change: all(change["from"][k] == old.get(k) for k in DATA_FIELDS if k in change["from"])
    return rest(old) == rest(record["identity"]) and any(left_old(c) for c in changes)


def seed_run(out: Path, source: Path) -> Path:
    """Fill an empty run folder ``out`` from the snapshot ``source`` (its files checked against their sha256)."""
    meta_path = source / SNAPSHOT_JSON
    if not meta_path.is_file():
        raise FileNotFoundError(f"{source} is not a training snapshot (no {SNAPSHOT_JSON})")
    meta = json.loads(meta_path.read_text())
    if meta.get("format") != FORMAT:
        raise ValueError(f"{meta_path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    for rel, digest in meta["files"].items():
        path = source / rel
        if not path.is_file():
            raise FileNotFoundError(f"snapshot {source} lacks {rel}")
        if file_sha256(path) != digest:
            raise ValueError(f"snapshot {source}: {rel} does not match its recorded sha256 (changed or damaged)")
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"--resume-from seeds an empty --out; {out} is not empty (re-run without --resume-from "
                         f"to resume it)")
    out.mkdir(parents=True, exist_ok=True)
    for rel in meta["files"]:
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source / rel, out / rel)
    return out / meta["checkpoint"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN", type=Path, help="a `slim-policy train` run directory")
    p.add_argument("--to", type=Path, required=True,
                   help="snapshot folder, e.g. leaderboard/candidates/<run> (an older snapshot of the run is replaced)")


def run(args: argparse.Namespace) -> int:
    record = snapshot(args.run_dir, args.to)
    size = sum((args.to / rel).stat().st_size for rel in record["files"])
    print(f"snapshot of {args.run_dir} at step {record['step']} in {args.to} ({size / 2 ** 20:.1f} MiB, "
          f"{len(record['files'])} files); resume elsewhere with the run's `slim-policy train` arguments and "
          f"--resume-from {args.to}")
    return 0
