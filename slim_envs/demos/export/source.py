"""Reading a demo directory for export: every demo of every task file, in order, with decoded views.

Order (what every exporter follows): task files in name order (``demo_files``), demos in numeric order
(demo_0, demo_1, ..., demo_10). Frames come out upright (row 0 the top), RGB uint8, resized with
area averaging (``slim_envs.resizing``) when an ``image_size`` other than the stored one is asked for.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Iterator

import h5py
import numpy as np

from slim_envs.demos import layout
from slim_envs.demos.check import demo_files, open_demo_file
from slim_envs.demos.frames import FrameReader
from slim_envs.progress import progress_bar as shared_progress_bar
from slim_envs.resizing import resize


def _text(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


@dataclasses.dataclass(frozen=True)
class SourceFile:
    path: Path
    env_args: dict
    demos: tuple[str, ...]         # demo_<i> names in numeric order

    @property
    def image_size(self) -> int:
        return int(self.env_args["env_kwargs"]["image_size"])


@dataclasses.dataclass
class SourceDemo:
    """One demo, its arrays in memory; ``views`` only when asked for (they are the large part)."""
    file: str                       # the task file's name, e.g. carrot_in_bowl.hdf5
    name: str                       # demo_<i>
    attrs: dict
    actions: np.ndarray             # (T, 7) float32
    proprio: np.ndarray             # (T, 17) float32
    rewards: np.ndarray             # (T,) float32
    dones: np.ndarray               # (T,) uint8
    states: np.ndarray              # (T, N) float64
    views: dict[str, np.ndarray]    # view -> (T, S, S, 3) uint8

    @property
    def length(self) -> int:
        return int(len(self.actions))

    @property
    def instruction(self) -> str:
        return _text(self.attrs["instruction"])

    @property
    def condition(self) -> str:
        return _text(self.attrs["condition"])

    @property
    def source(self) -> str:
        return f"{self.file}/{self.name}"


def scan(directory: str | Path) -> list[SourceFile]:
    """The task files of ``directory`` and their demos; raises ValueError for a file that is not a demo file."""
    out = []
    for path in demo_files(Path(directory)):
        with open_demo_file(path) as f:
            if "data" not in f or "env_args" not in f["data"].attrs:
                raise ValueError(f"{path.name}: not a slim-bench demo file (no data group with env_args); "
                                 f"`slim-envs demos verify {directory}` says what is wrong")
            demos = tuple(layout.sorted_demo_names(f["data"].keys()))
            out.append(SourceFile(path, json.loads(f["data"].attrs["env_args"]), demos))
    if not any(s.demos for s in out):
        raise ValueError(f"no demos in {directory}")
    return out


def read_demo(group: h5py.Group, file: str, *, views: bool = True, image_size: int | None = None) -> SourceDemo:
    decoded = {}
    if views:
        for view in layout.VIEWS:
            frames = FrameReader.of(group, view).read_all()
            decoded[view] = resize(frames, image_size) if image_size else frames
    return SourceDemo(file=file, name=group.name.rsplit("/", 1)[-1], attrs=dict(group.attrs),
                      actions=group["actions"][()], proprio=group["obs/proprio"][()],
                      rewards=group["rewards"][()], dones=group["dones"][()], states=group["states"][()],
                      views=decoded)


def progress_bar(files: list[SourceFile], desc: str, enabled: bool):
    return shared_progress_bar(total=sum(len(f.demos) for f in files), unit="demo", desc=desc,
                               disable=not enabled, leave=False)


def iter_demos(files: list[SourceFile], *, views: bool = True, image_size: int | None = None,
               show_progress: bool = False) -> Iterator[SourceDemo]:
    with progress_bar(files, "export", show_progress) as bar:
        for src in files:
            with h5py.File(src.path, "r") as f:
                for name in src.demos:
                    yield read_demo(f["data"][name], src.path.name, views=views, image_size=image_size)
                    bar.update()
