"""Training data: the demonstration windows, their normalisation, and batches for the objectives.

Windows come from slim_policy.demo_dataset.DemoWindowDataset (one per stored step t of every demo: the
views at t and t+H, proprio, the raw action chunk with its padding mask, the instruction), read channels
last as uint8. Collation (in DataLoader workers) stacks the views in the adapter's order and normalises
actions and proprio with the run's NormStats; ``to_batch`` (in the training process) resizes and
normalises the images on the training device, looks the instruction up in the language cache and
attaches the pre-drawn flow-matching randomness.
"""
from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import torch

from slim_policy.adapter import VIEWS
from slim_policy.config import SlimConfig
from slim_policy.language import LanguageCache, build_encoder
from slim_policy.normalize import Normalizer, NormStats
from slim_policy.objectives import Batch
from slim_policy.packed_dataset import PackedLanguage, PackedWindowDataset, is_pack
from slim_policy.vision import preprocess


@dataclass
class Collated:
    images: torch.Tensor            # (B, V, S, S, 3) uint8
    future_images: torch.Tensor | None   # (B, V, S, S, 3) uint8; None when the dataset has no future views
    proprio: torch.Tensor           # (B, P) normalised
    actions: torch.Tensor           # (B, H, A) normalised
    action_mask: torch.Tensor       # (B, H) bool
    instructions: list[str]
    indices: torch.Tensor | None = None   # (B,) int64 window indices (the latent cache reads by them)


class Collate:
    """Picklable collate function (workers get a copy): stacks window samples and normalises them."""

    def __init__(self, stats: NormStats):
        self.stats = stats

    def __call__(self, samples: Sequence[dict[str, Any]]) -> Collated:
        proprio = torch.stack([s["proprio"] for s in samples]).numpy()                  # (B, P)
        if self.stats.proprio is not None:
            proprio = self.stats.proprio.normalize(proprio)
        actions = self.stats.action.normalize(torch.stack([s["actions"] for s in samples]).numpy())  # (B, H, A)

        def views(prefix: str) -> torch.Tensor:
            return torch.stack([torch.stack([s[prefix + v] for v in VIEWS]) for s in samples])   # (B, V, S, S, 3)

        return Collated(
            images=views(""), future_images=views("future_") if "future_" + VIEWS[0] in samples[0] else None,
            proprio=torch.from_numpy(np.ascontiguousarray(proprio, np.float32)),
            actions=torch.from_numpy(np.ascontiguousarray(actions, np.float32)),
            action_mask=torch.stack([s["action_mask"] for s in samples]),
            instructions=[str(s["instruction"]) for s in samples],
            indices=torch.tensor([int(s["index"]) for s in samples]) if "index" in samples[0] else None,
        )


def seed_worker(worker_id: int) -> None:
    """DataLoader worker init: seed Python's and NumPy's global RNGs from the worker's torch seed (which
    the loader derives from its seeded generator), so any randomness a dataset uses is reproducible."""
    seed = torch.initial_seed() % 2 ** 32
    random.seed(seed)
    np.random.seed(seed)


def to_batch(c: Collated, language: LanguageCache, image_size: int, device: torch.device, stage: int,
             tau: torch.Tensor, noise: torch.Tensor) -> Batch:
    lang, lang_mask = language.batch(c.instructions, device)                           # (B, L, Dl), (B, L)
    return Batch(
        images=preprocess(c.images.to(device, non_blocking=True), image_size),          # (B, V, 3, S, S)
        proprio=c.proprio.to(device),
        actions=c.actions.to(device),
        lang=lang, lang_mask=lang_mask,
        future_images=(preprocess(c.future_images.to(device, non_blocking=True), image_size)
                       if stage == 1 else None),
        action_mask=c.action_mask.to(device),
        tau=tau.to(device), noise=noise.to(device),
    )


def build_dataset(data: str, cfg: SlimConfig, stage: int = 1, frame_cache: bool = False):
    """Every demo file in ``data`` (a directory, or one file), windows of the config's horizon H. Only
    Stage 1 (the forward-dynamics target) reads the future views; Stage 2 skips decoding them.
    ``frame_cache``: keep every view decoded and resized to the model's image size in RAM (see
    slim_policy.demo_dataset). ``data`` may also be a pack (slim_policy.train.pack_subset, ``.npz``): its
    views are resized already and in RAM, and nothing of MuJoCo, HDF5 or the JPEG codec is imported, so
    training runs where they are absent."""
    if cfg.vision.num_views != len(VIEWS):
        raise ValueError(f"the demos have {len(VIEWS)} views; the config expects {cfg.vision.num_views}")
    if is_pack(data):
        return PackedWindowDataset(data, cfg.horizon, cfg.vision.image_size, VIEWS, future_views=stage == 1)
    from slim_policy.demo_dataset import DemoWindowDataset   # h5py and the frame codecs: demo files only

    return DemoWindowDataset(data, cfg.horizon, image_dtype="uint8", channels_first=False, views=VIEWS,
                             future_views=stage == 1, frame_size=cfg.vision.image_size if frame_cache else None)


def language_encoder_for(dataset, cfg: SlimConfig, data: str, language_path: str | None = None):
    """The frozen encoder; for a pack, its precomputed embeddings (the encoder may not exist there)."""
    if isinstance(dataset, PackedWindowDataset):
        if dataset.language_encoder != cfg.language.encoder:
            raise ValueError(f"{data} holds {dataset.language_encoder} embeddings; the config uses "
                             f"{cfg.language.encoder}")
        return PackedLanguage(dataset.language_encoder, dataset.embeddings)
    return build_encoder(cfg.language, path=language_path, device="cpu")


def norm_stats_of(dataset) -> NormStats:
    """1st/99th percentiles of every action and proprio dimension over all steps of the dataset's demos
    (every stored step counts once; window padding does not). A pack carries the stats of its whole
    source set, fitted when it was made."""
    if isinstance(dataset, PackedWindowDataset):
        return dataset.stats
    import h5py

    actions, proprio = [], []
    files: dict[int, list[str]] = {}
    for k, name, *_ in dataset.demos:
        files.setdefault(k, []).append(name)
    for k, names in files.items():
        with h5py.File(dataset.files[k], "r") as f:
            for name in names:
                actions.append(f["data"][name]["actions"][()])
                proprio.append(f["data"][name]["obs/proprio"][()])
    return NormStats(action=Normalizer.fit(np.concatenate(actions)), proprio=Normalizer.fit(np.concatenate(proprio)))
