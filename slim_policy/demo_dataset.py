"""Training windows from slim-bench demo files (``slim-envs demos``; layout in ``slim_envs.demos.layout``).

One sample per stored step t of every demo (t = 0 .. T-1):

    workspace_rgb, wrist_rgb         obs_t views: uint8 (3, S, S) by default (channels first, row 0 the
                                     top); image_dtype="float32" gives float32 in [0, 1]
    proprio                          float32 (17,)  obs_t proprio
    actions                          float32 (H, 7) a_t .. a_{t+H-1}; past the demo's end padded with its
                                     last action
    action_mask                      bool (H,)      True where the action is real, False where padded
    future_workspace_rgb, future_wrist_rgb
                                     the views at t+H, clamped to the last stored frame T-1 (left out
                                     with future_views=False)
    future_clamped                   bool           t+H > T-1 (the future views are the last frame)
    instruction, task                str
    file, demo, t                    int            where the sample came from (file index in ``files``)

``frame_size=S`` (the trainer's ``--frame-cache``) decodes each demo's views once, resizes them to S x S with
the model's own resize (slim_policy.vision.resize_frames) and keeps them in RAM, so later epochs skip the
JPEG decode and the resize. The 750 benchmark demos at the tiny preset's 64 px take ~3.7 GB. Each process
keeps its own cache (a DataLoader worker builds one too, and loses it when the loader is rebuilt at the next
epoch), so it pays off with ``workers=0``.

Files are opened lazily, once per process: h5py handles do not survive fork, so the parent never keeps
one open (``__init__`` only reads the index and closes) and a DataLoader worker opens its own on first
use (a handle opened before a fork is never used after it: handles are keyed by process id).
"""
from __future__ import annotations

import bisect
import json
import os
from pathlib import Path
from typing import Sequence

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from slim_envs.demos.frames import FrameReader
from slim_policy.vision import resize_frames

VIEWS = ("workspace_rgb", "wrist_rgb")
IMAGE_DTYPES = ("uint8", "float32")


def _demo_names(data: h5py.Group) -> list[str]:
    """demo_<i> in numeric order."""
    return sorted((n for n in data.keys() if n.startswith("demo_") and n[5:].isdigit()), key=lambda n: int(n[5:]))


def _resolve(paths) -> list[Path]:
    items = [paths] if isinstance(paths, (str, Path)) else list(paths)
    out: list[Path] = []
    for item in map(Path, items):
        if item.is_dir():
            out += sorted(item.glob("*.hdf5"))
        elif item.is_file():
            out.append(item)
        else:
            raise FileNotFoundError(f"{item}: no such demo file or directory")
    if not out:
        raise FileNotFoundError(f"no demo files (*.hdf5) in {', '.join(map(str, items))}")
    return out


NUMERIC_KEYS = ("actions", "obs/proprio")   # what training normalises and learns from


def check_numeric(group, path, name: str) -> None:
    """Refuse a demo whose actions or proprio are not all finite real numbers, in one sentence naming the
    file, the demo, the array and the first bad step: NaN would reach the normalisation statistics and
    every weight, text would fail deep inside NumPy without saying where it came from."""
    for key in NUMERIC_KEYS:
        if key not in group:
            raise ValueError(f"{path}: {name} has no {key}; it is not a slim-bench demo (`slim-envs demos verify`)")
        values = group[key][()]
        if values.dtype.kind not in "iuf":
            raise ValueError(f"{path}: {name}/{key} holds {values.dtype} values, not numbers; fix or remove "
                             "that demo (`slim-envs demos verify` checks a demo directory)")
        bad = ~np.isfinite(values)
        if bad.any():
            step = int(np.argwhere(bad)[0][0])
            raise ValueError(f"{path}: {name}/{key} holds a non-finite value ({values[bad][0]}) at step {step}; "
                             "nothing was written: fix or remove that demo")


class DemoWindowDataset(Dataset):
    """(observation, action chunk, future views) windows over every step of every demo in ``paths``."""

    def __init__(self, paths: str | Path | Sequence[str | Path], horizon: int, *, image_dtype: str = "uint8",
                 channels_first: bool = True, views: Sequence[str] = VIEWS, future_views: bool = True,
                 frame_size: int | None = None):
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if frame_size is not None and frame_size < 1:
            raise ValueError(f"frame_size must be >= 1, got {frame_size}")
        self.frame_size = frame_size
        if image_dtype not in IMAGE_DTYPES:
            raise ValueError(f"image_dtype must be one of {IMAGE_DTYPES}, got {image_dtype!r}")
        self.horizon = int(horizon)
        self.image_dtype = image_dtype
        self.channels_first = channels_first
        self.views = tuple(views)
        self.future_views = bool(future_views)   # False: no future_<view> keys (Stage 2 never reads them)
        self.files = _resolve(paths)
        self.demos: list[tuple[int, str, int, str, str]] = []   # (file index, demo, T, instruction, task)
        for k, path in enumerate(self.files):
            with h5py.File(path, "r") as f:
                data = f["data"]
                task = json.loads(data.attrs["env_args"])["env_kwargs"]["task"]
                for name in _demo_names(data):
                    g = data[name]
                    check_numeric(g, path, name)
                    self.demos.append((k, name, int(g["actions"].shape[0]), str(g.attrs["instruction"]), task))
        self._starts = np.cumsum([0] + [d[2] for d in self.demos]).tolist()
        self._pid: int | None = None
        self._handles: dict[int, h5py.File] = {}
        self._small: dict[int, tuple[np.ndarray, np.ndarray]] = {}   # demo -> (actions, proprio), per process
        self._frames: dict[tuple[int, str], np.ndarray] = {}   # (demo, view) -> resized frames (frame_size)

    def __len__(self) -> int:
        return self._starts[-1]

    def locate(self, index: int) -> tuple[int, int]:
        """(demo number, step t) of a sample index."""
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} out of range (0..{len(self) - 1})")
        d = bisect.bisect_right(self._starts, index) - 1
        return d, index - self._starts[d]

    def __getstate__(self):   # spawn-started workers get the index, never a handle
        state = self.__dict__.copy()
        state.update(_pid=None, _handles={}, _small={}, _frames={})
        return state

    def _group(self, d: int) -> h5py.Group:
        if self._pid != os.getpid():   # a forked worker: the parent's handles (if any) are not ours
            self._pid, self._handles, self._small, self._frames = os.getpid(), {}, {}, {}
        k, name = self.demos[d][0], self.demos[d][1]
        if k not in self._handles:
            self._handles[k] = h5py.File(self.files[k], "r")
        return self._handles[k]["data"][name]

    def _image(self, frame: np.ndarray) -> torch.Tensor:
        # Transposed by numpy: torch's multi-threaded copy of a permuted uint8 tensor is ~100x slower on a
        # busy machine (its threads wait for cores), and loader workers run many of these.
        frame = np.ascontiguousarray(frame.transpose(2, 0, 1) if self.channels_first else frame)   # (3, S, S)
        out = torch.from_numpy(frame)
        return out.float().div_(255.0) if self.image_dtype == "float32" else out

    def __getitem__(self, index: int) -> dict:
        d, t = self.locate(index)
        group = self._group(d)
        if d not in self._small:   # small per-step arrays: read once per demo per process
            self._small[d] = (group["actions"][()], group["obs/proprio"][()])
        actions, proprio = self._small[d]
        length, h = len(actions), self.horizon
        chunk = actions[t:t + h]
        mask = np.zeros(h, bool)
        mask[:len(chunk)] = True
        if len(chunk) < h:
            chunk = np.concatenate([chunk, np.repeat(actions[-1:], h - len(chunk), axis=0)])   # (H, 7)
        future = min(t + h, length - 1)
        sample = {
            "proprio": torch.from_numpy(proprio[t].copy()),
            "actions": torch.from_numpy(np.ascontiguousarray(chunk, np.float32)),
            "action_mask": torch.from_numpy(mask),
            "future_clamped": t + h > length - 1,
            "instruction": self.demos[d][3], "task": self.demos[d][4],
            "file": self.demos[d][0], "demo": d, "t": t, "index": index,
        }
        for view in self.views:
            frames = self._cached(d, group, view) if self.frame_size else FrameReader.of(group, view)
            sample[view] = self._image(frames[t])
            if self.future_views:
                sample[f"future_{view}"] = self._image(frames[future])
        return sample

    def _cached(self, d: int, group: h5py.Group, view: str) -> np.ndarray:
        """(T, S, S, 3) uint8: every frame of the view, decoded (JPEG or gzip) and resized once."""
        key = (d, view)
        if key not in self._frames:
            self._frames[key] = resize_frames(FrameReader.of(group, view).read_all(), self.frame_size)
        return self._frames[key]

    def close(self) -> None:
        for f in self._handles.values():
            f.close()
        self._handles, self._small, self._frames = {}, {}, {}
