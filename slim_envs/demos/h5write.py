"""Writing demo groups and assembling a task file, deterministically and atomically.

A demo is first written into an in-memory HDF5 image (the worker does that, so compression runs in
parallel and a remote worker needs no shared disk), staged as its own file, and finally copied group by
group (H5Ocopy: compressed chunks are copied, not recompressed) into ``<stem>.hdf5.tmp``, which is renamed
over the task file. HDF5 writes no timestamps here (h5py leaves object time tracking off), so the same
demos in the same order give the same bytes, however many runs or workers produced them.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Iterable

import h5py
import numpy as np

from slim_envs.demos import frames, layout
from slim_envs.demos.record import DemoArrays

STAGED_GROUP = "demo"


def write_demo(group: h5py.Group, demo: DemoArrays) -> None:
    codec = frames.codec_from_attrs(demo.attrs)
    for path, array in demo.datasets.items():
        array = np.ascontiguousarray(array)
        if path.startswith("obs/") and path[4:] in layout.VIEWS:
            frames.write_frames(group, path, array, codec)
        else:
            group.create_dataset(path, data=array, **layout.ARRAY_COMPRESSION)
    for name, value in demo.attrs.items():
        group.attrs[name] = value


def demo_file_image(demo: DemoArrays, name: str = "demo") -> bytes:
    """The bytes of an HDF5 file holding ``demo`` as group ``demo`` (built in memory, never on disk)."""
    # The core driver needs a file name even without a backing store; it is not part of the image.
    with h5py.File(f"{name}.inmemory.hdf5", "w", driver="core", backing_store=False) as f:
        write_demo(f.create_group(STAGED_GROUP), demo)
        f.flush()
        return f.id.get_file_image()


def write_bytes_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# A source of one demo: a callable that opens it and returns (h5py file to close, group to copy).
DemoSource = Callable[[], tuple[h5py.File, h5py.Group]]


def staged_source(path: Path) -> DemoSource:
    def open_it():
        f = h5py.File(path, "r")
        return f, f[STAGED_GROUP]
    return open_it


def existing_source(path: Path, name: str) -> DemoSource:
    """A demo of an already built task file (used when a finished file is extended with more demos)."""
    def open_it():
        f = h5py.File(path, "r")
        return f, f["data"][name]
    return open_it


def build_task_file(path: Path, sources: Iterable[DemoSource], env_args: str) -> int:
    """Write ``data/demo_0..`` from ``sources`` (in order) into ``path`` atomically; returns the demo count."""
    tmp = path.with_name(path.name + ".tmp")
    total = count = 0
    with h5py.File(tmp, "w") as out:
        data = out.create_group("data")
        for i, open_source in enumerate(sources):
            src_file, group = open_source()
            try:
                src_file.copy(group, data, name=layout.demo_name(i))
                total += int(group.attrs["num_samples"])
            finally:
                src_file.close()
            count += 1
        data.attrs["total"] = total
        data.attrs["env_args"] = env_args
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return count
