"""Shared helpers of the demo tests (no tests here): one small generated dataset per session.

The dataset is cached in this module rather than in a fixture, because a fixture imported into several
test modules would run once per module; each module wraps ``reference`` in its own fixture.
"""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import h5py

from slim_envs.demos import layout

TASK = "carrot_in_bowl"
SIZE = 64
PER_TASK = 2
_CACHE: dict = {}


def config(out: Path, **kw):
    from slim_envs.demos.generate import DemoConfig
    opts = dict(tasks=(TASK,), conditions=("nominal",), per_task=PER_TASK, out=str(out), image_size=SIZE)
    opts.update(kw)
    return DemoConfig(**opts)


def reference(base: Path) -> Path:
    """An uninterrupted generation with two worker processes (the other tests resume with one)."""
    if "dir" not in _CACHE:
        from slim_envs.demos.generate import generate
        out = Path(base) / "demos_reference"
        generate(config(out, workers=2), show_progress=False)
        _CACHE["dir"] = out
    return _CACHE["dir"]


def task_file(directory: Path) -> Path:
    return Path(directory) / layout.file_name(TASK, "nominal")


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def copy_dataset(src: Path, dst: Path) -> Path:
    """A copy of the task file alone (what the corruption tests damage)."""
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copy(task_file(src), task_file(dst))
    return dst


def one_demo_dataset(src: Path, dst: Path) -> Path:
    """A directory whose task file holds only demo_0 of ``src`` (keeps rerender tests short)."""
    from slim_envs.demos.h5write import build_task_file, existing_source
    dst.mkdir(parents=True, exist_ok=True)
    with h5py.File(task_file(src), "r") as f:
        env_args = f["data"].attrs["env_args"]
    build_task_file(task_file(dst), [existing_source(task_file(src), "demo_0")], env_args)
    return dst
