"""``slim-envs demos export DIR --format robomimic``: HDF5 files robomimic's ``SequenceDataset`` reads as they are.

One output file per task file of DIR, with the same name. Differences from the demo file (which is
already robomimic's layout):

    data                          attrs total, env_args (the source's JSON plus "exported_by")
    data/demo_<i>/obs/<view>      (T, S, S, 3) uint8, decoded (robomimic reads raw arrays, not JPEG bytes),
                                  row 0 the top, one frame per chunk, gzip 4; S = --image-size
    data/demo_<i>/next_obs/...    obs_{t+1}; the last step repeats obs_{T-1} (the observation after the final
                                  action is not stored in a demo; dones marks that step). Image chunks are
                                  copied compressed from obs, so next_obs costs disk, not time
    data/demo_<i>/{actions, rewards, dones, states}, attrs (num_samples, instruction, ...) as in the source
    mask/train, mask/valid        demo names as bytes; every 10th demo (demo_9, demo_19, ...) is valid, and
                                  at least one when a file has two demos or more

robomimic's config names the keys: ``obs_keys`` workspace_rgb / wrist_rgb (modality "rgb") and proprio
("low_dim"). env_args keeps ``"type": "slim_envs"``, which robomimic's env factory does not know: train with
rollouts off (``experiment.rollout.enabled = False``) and score the policy with ``slim-envs eval``.
"""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from slim_envs.demos import layout
from slim_envs.demos.export.source import SourceFile, progress_bar, read_demo
from slim_envs.demos.frames import GZIP
from slim_envs.registry import register_exporter

VALID_EVERY = 10
LOW_DIM = ("proprio",)


def split(names: list[str]) -> tuple[list[str], list[str]]:
    """(train, valid): demo i is valid when i % 10 == 9; a file of 2..9 demos gets its last as valid."""
    valid = [n for i, n in enumerate(names) if i % VALID_EVERY == VALID_EVERY - 1]
    if not valid and len(names) >= 2:
        valid = [names[-1]]
    return [n for n in names if n not in valid], valid


def _write_views(group: h5py.Group, views: dict[str, np.ndarray]) -> None:
    for view, frames in views.items():
        obs = group.create_dataset(f"obs/{view}", data=frames, chunks=(1,) + frames.shape[1:], **GZIP)
        nxt = group.create_dataset(f"next_obs/{view}", shape=frames.shape, dtype=np.uint8,
                                   chunks=(1,) + frames.shape[1:], **GZIP)
        zeros = (0,) * (frames.ndim - 1)
        for t in range(len(frames)):
            src = min(t + 1, len(frames) - 1)
            mask, chunk = obs.id.read_direct_chunk((src,) + zeros)
            nxt.id.write_direct_chunk((t,) + zeros, chunk, mask)


def _write_demo(data: h5py.Group, name: str, src_group: h5py.Group, file: str, image_size: int) -> int:
    demo = read_demo(src_group, file, image_size=image_size)
    g = data.create_group(name)
    _write_views(g, demo.views)
    nxt_proprio = np.concatenate([demo.proprio[1:], demo.proprio[-1:]])
    g.create_dataset("obs/proprio", data=demo.proprio, **layout.ARRAY_COMPRESSION)
    g.create_dataset("next_obs/proprio", data=nxt_proprio, **layout.ARRAY_COMPRESSION)
    for key in ("actions", "rewards", "dones", "states"):
        g.create_dataset(key, data=getattr(demo, key), **layout.ARRAY_COMPRESSION)
    for key, value in demo.attrs.items():
        g.attrs[key] = value
    g.attrs["image_codec"] = "raw"
    g.attrs["image_size"] = image_size
    g.attrs["num_samples"] = demo.length
    return demo.length


def export_file(src: SourceFile, path: Path, image_size: int | None = None, bar=None) -> dict:
    size = image_size or src.image_size
    env_args = dict(src.env_args)
    env_args["env_kwargs"] = {**env_args["env_kwargs"], "image_size": size}
    env_args["image_storage"] = {"codec": "raw", "layout": "(T, S, S, 3) uint8, row 0 top", "chunks": "(1, S, S, 3)", **GZIP}
    env_args["next_obs"] = "obs_{t+1}; the last step repeats obs_{T-1} (dones = 1 there)"
    env_args["exported_by"] = "slim-envs demos export --format robomimic"
    tmp = path.with_name(path.name + ".tmp")
    total = 0
    with h5py.File(src.path, "r") as f, h5py.File(tmp, "w") as out:
        data = out.create_group("data")
        for name in src.demos:
            total += _write_demo(data, name, f["data"][name], src.path.name, size)
            if bar is not None:
                bar.update()
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps(env_args, sort_keys=True)
        train, valid = split(list(src.demos))
        for key, names in (("train", train), ("valid", valid)):
            out.create_dataset(f"mask/{key}", data=np.array([n.encode() for n in names], dtype="S"))
    tmp.replace(path)
    return {"file": path.name, "demos": len(src.demos), "steps": total, "train": len(train), "valid": len(valid)}


@register_exporter("robomimic")
def export(files: list[SourceFile], out: Path, image_size: int | None = None, show_progress: bool = False) -> list[dict]:
    with progress_bar(files, "export", show_progress) as bar:
        return [export_file(src, Path(out) / src.path.name, image_size, bar) for src in files]
