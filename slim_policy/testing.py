"""Helpers for tests and smoke checks: the tiny preset with the hash language encoder, random batches.

The hash encoder is a test/ablation encoder (see slim_policy.language); these helpers exist so the unit
tests need no language-model weights and stay fast.
"""
from __future__ import annotations

import contextlib
import dataclasses
from typing import Iterator

import torch

from slim_policy.config import SlimConfig, get_config
from slim_policy.objectives import Batch
from slim_policy.vision import preprocess

LANG_TOKENS = 6


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run with n intra-op threads, then restore. Tiny models gain nothing from a second thread, and on
    a shared 2-core machine an oversubscribed pool waits for its slowest thread (10x slower, measured)."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def tiny_hash_config(**changes) -> SlimConfig:
    cfg = get_config("tiny")
    cfg = dataclasses.replace(cfg, language=dataclasses.replace(cfg.language, encoder="hash"))
    return dataclasses.replace(cfg, **changes)


def random_views(cfg: SlimConfig, batch: int, generator: torch.Generator, size: int | None = None) -> torch.Tensor:
    size = size or cfg.vision.image_size
    return torch.randint(0, 256, (batch, cfg.vision.num_views, size, size, 3), generator=generator,
                         dtype=torch.uint8)                                             # (B, V, S, S, 3)


def random_batch(cfg: SlimConfig, batch: int, generator: torch.Generator) -> Batch:
    s = cfg.vision.image_size
    lang_mask = torch.ones(batch, LANG_TOKENS, dtype=torch.bool)
    lang_mask[0, LANG_TOKENS // 2:] = False          # one padded instruction exercises the key mask
    return Batch(
        images=preprocess(random_views(cfg, batch, generator), s),
        proprio=torch.randn(batch, cfg.proprio_dim, generator=generator),
        actions=torch.rand(batch, cfg.horizon, cfg.action_dim, generator=generator) * 2 - 1,
        lang=torch.randn(batch, LANG_TOKENS, cfg.language.dim, generator=generator),
        lang_mask=lang_mask,
        future_images=preprocess(random_views(cfg, batch, generator), s),
    )
