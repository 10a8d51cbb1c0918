"""``slim-envs demos export DIR --format {lerobot,robomimic} --out OUT``: demos for the tools people train with.

    lerobot    a LeRobotDataset v3.0 (parquet + one mp4 per view), read by ``lerobot.datasets.LeRobotDataset``
               (lerobot >= 0.4): ``slim_envs.demos.export.lerobot``
    robomimic  HDF5 with decoded uint8 views, next_obs and train/valid masks, read by robomimic's
               ``SequenceDataset`` (0.3): ``slim_envs.demos.export.robomimic``

OUT is written whole or not at all: the export goes to ``OUT.partial`` and is renamed into place at the
end; an existing OUT is refused unless ``--force`` (which replaces it).
"""
from __future__ import annotations

import shutil
from pathlib import Path

from slim_envs.demos.export.source import scan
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
