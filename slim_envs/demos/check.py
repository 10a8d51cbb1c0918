"""Structural checks of a demo file: every problem is reported naming the file, the demo and what is wrong.

Catches what a crash, a copy or an edit leaves behind: a truncated or non-HDF5 file, a missing group,
dataset or attribute, a wrong dtype or shape, datasets of different lengths, and data that cannot be read
back (a chunk cut off or corrupted).
"""
from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import h5py
import numpy as np

from slim_envs.demos import layout
from slim_envs.demos.frames import CODECS, FrameReader, codec_of
from slim_envs.spec import ACTION_DIM, PROPRIO_DIM


@dataclasses.dataclass(frozen=True)
class DemoCheck:
    file: str
    demo: str | None        # None: a problem of the file itself
    problems: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.problems

    def text(self) -> str:
        where = f"{self.file} {self.demo}" if self.demo else self.file
        return "\n".join(f"{where}: {p}" for p in self.problems)


def demo_files(directory: Path) -> list[Path]:
    """The task files of a demo directory (in name order)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"{directory} is not a directory")
    files = sorted(p for p in directory.glob(f"*{layout.SUFFIX}") if p.is_file())
    if not files:
        raise FileNotFoundError(f"no demo files (*{layout.SUFFIX}) in {directory}")
    return files


def open_demo_file(path: Path) -> h5py.File:
    """Open read-only, turning HDF5's low-level errors into one clear line."""
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        size = path.stat().st_size if path.exists() else 0
        match = re.search(r"stored_eof = (\d+)", str(exc))
        if match:
            raise ValueError(f"{path.name}: truncated: {size} of its {int(match.group(1))} bytes are on disk (an "
                             "interrupted copy or download?), so none of its demos can be read") from exc
        raise ValueError(f"{path.name}: cannot be opened as HDF5 ({size} bytes; not an HDF5 file or damaged): "
                         f"{exc}") from exc


def check_file(path: Path) -> tuple[list[DemoCheck], dict]:
    """Check every demo of one file; returns the checks and the file's env_args (empty if unreadable)."""
    name = path.name
    try:
        f = open_demo_file(path)
    except ValueError as exc:
        return [DemoCheck(name, None, (str(exc).split(": ", 1)[1],))], {}
    with f:
        if "data" not in f or not isinstance(f["data"], h5py.Group):
            return [DemoCheck(name, None, ("missing group 'data'",))], {}
        data = f["data"]
        env_args, file_problems = _env_args(data)
        demos = layout.sorted_demo_names(data.keys())
        if not demos:
            file_problems.append("'data' holds no demo_<i> groups")
        expected = [layout.demo_name(i) for i in range(len(demos))]
        if demos != expected:
            file_problems.append(f"demo groups are not numbered 0..{len(demos) - 1}: {', '.join(demos[:8])}")
        checks = [DemoCheck(name, None, tuple(file_problems))] if file_problems else []
        total = 0
        for demo in demos:
            problems, steps = _check_demo(data[demo], env_args)
            total += steps
            checks.append(DemoCheck(name, demo, tuple(problems)))
        if "total" in data.attrs and all(c.ok for c in checks) and int(data.attrs["total"]) != total:
            checks.append(DemoCheck(name, None, (f"data.attrs['total'] is {int(data.attrs['total'])} but the demos "
                                                 f"hold {total} steps",)))
    return checks, env_args


def _env_args(data: h5py.Group) -> tuple[dict, list[str]]:
    problems = [f"missing attribute data.attrs[{k!r}]" for k in ("total", "env_args") if k not in data.attrs]
    if "env_args" not in data.attrs:
        return {}, problems
    try:
        return json.loads(data.attrs["env_args"]), problems
    except (TypeError, ValueError) as exc:
        return {}, problems + [f"data.attrs['env_args'] is not JSON: {exc}"]


def _check_demo(group: h5py.Group, env_args: dict) -> tuple[list[str], int]:
    problems = [f"missing attribute {a!r}" for a in layout.DEMO_ATTRS if a not in group.attrs]
    image_size = int(group.attrs.get("image_size", env_args.get("env_kwargs", {}).get("image_size", 0)) or 0)
    codec = codec_of(group)
    if codec not in CODECS:
        return [f"unknown image_codec {codec!r} (expected one of {', '.join(CODECS)})"], 0
    schema = layout.dataset_schema(image_size, PROPRIO_DIM, env_args.get("state_size"), codec)
    length = None
    if "actions" in group and isinstance(group["actions"], h5py.Dataset):
        length = group["actions"].shape[0] if group["actions"].ndim else None
    for path, (tail, dtype) in schema.items():
        if path not in group or not isinstance(group[path], h5py.Dataset):
            problems.append(f"missing dataset {path!r}")
            continue
        ds = group[path]
        if ds.dtype != dtype:
            problems.append(f"{path} has dtype {ds.dtype}, expected {dtype}")
        if length is not None and (ds.ndim == 0 or ds.shape[0] != length):
            problems.append(f"{path} has {ds.shape[0] if ds.ndim else 0} steps but actions has {length}")
        if tail is not None and ds.shape[1:] != tail:
            expected = "(T, " + ", ".join(map(str, tail)) + ")" if tail else "(T,)"
            problems.append(f"{path} has shape {ds.shape}, expected {expected}")
        elif tail is None and ds.ndim != 2:
            problems.append(f"{path} has shape {ds.shape}, expected (T, state size)")
    if "num_samples" in group.attrs and length is not None and int(group.attrs["num_samples"]) != length:
        problems.append(f"num_samples is {int(group.attrs['num_samples'])} but actions has {length} steps")
    if length == 0:
        problems.append("the demo has no steps")
    if not problems:
        problems += _read_back(group, schema)
    if not problems and codec == "jpeg":
        problems += _decode_back(group, image_size)
    if not problems and group["dones"][-1] != 1:
        problems.append("dones[-1] is not 1")
    if not problems and not np.all(np.abs(group["actions"][()]) <= 1.0):
        problems.append(f"actions outside [-1, 1] (the {ACTION_DIM}-D action range)")
    return problems, int(length or 0)


def _decode_back(group: h5py.Group, image_size: int) -> list[str]:
    """Decode every JPEG frame: a damaged frame, or one of the wrong size, is named with its step."""
    expected = (image_size, image_size, 3)
    for view in layout.VIEWS:
        reader = FrameReader.of(group, view)
        if reader.frame_shape != expected:
            return [f"obs/{view} says its frames are {reader.frame_shape}, expected {expected}"]
        for t in range(len(reader)):
            try:
                reader[t]
            except ValueError as exc:
                return [f"obs/{view}[{t}]: {exc}"]
    return []


def _read_back(group: h5py.Group, schema: dict) -> list[str]:
    """Read every chunk: a truncated or damaged file fails here, on the dataset that lost data."""
    for path in schema:
        ds = group[path]
        try:
            ds[()]
        except (OSError, RuntimeError, ValueError) as exc:
            return [f"reading {path} failed (truncated or corrupted data): {exc}"]
    return []
