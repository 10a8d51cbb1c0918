"""``slim-envs demos export DIR --format {lerobot,robomimic} --out OUT``: demos for the tools people train with.

    lerobot    a LeRobotDataset v3.0 (parquet + one mp4 per view), read by ``lerobot.datasets.LeRobotDataset``
               (lerobot >= 0.4): ``slim_envs.demos.export.lerobot``
    robomimic  HDF5 with decoded uint8 views, next_obs and train/valid masks, read by robomimic's
               ``SequenceDataset`` (0.3): ``slim_envs.demos.export.robomimic``

OUT is written whole or not at all: the export goes to ``OUT.partial`` and is renamed into place at the
end; an existing OUT is refused unless ``--force`` (which replaces it). One export at a time writes an
OUT: a second one is refused (naming the first one's pid) while ``OUT.lock`` is held, as eval refuses a
second run into one folder.
"""
from __future__ import annotations

import shutil
from pathlib import Path

from slim_envs.demos.export.source import scan
from slim_envs.evaluation.run_lock import hold_lock
from slim_envs.registry import EXPORT_FORMATS as FORMATS
from slim_envs.registry import EXPORTERS


def export(directory: str | Path, fmt: str, out: str | Path, *, image_size: int | None = None,
           force: bool = False, show_progress: bool = False):
    exporter = EXPORTERS.get(fmt)   # a ValueError listing the formats for an unknown one; imports only its file
    if image_size is not None and image_size < 8:
        raise ValueError(f"--image-size must be at least 8 pixels, got {image_size}")
    out = Path(out)
    if Path(directory).resolve() == out.resolve():
        raise ValueError("--out must not be the demo directory itself")
    out.parent.mkdir(parents=True, exist_ok=True)
    busy = lambda pid: f"{out} is being written by another `demos export` (pid {pid}); wait for it or use another --out"
    with hold_lock(out.with_name(out.name + ".lock"), busy):
        return _export_locked(directory, exporter, out, image_size, force, show_progress)


def _export_locked(directory, exporter, out: Path, image_size, force: bool, show_progress: bool):
    if out.exists() and not force:
        raise FileExistsError(f"{out} exists; remove it, choose another --out, or pass --force to replace it")
    files = scan(directory)
    partial = out.with_name(out.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    try:
        result = exporter(files, partial, image_size, show_progress)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out)
    partial.rename(out)
    return result
