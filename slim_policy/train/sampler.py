"""Deterministic, resumable, data-parallel batch order.

Epoch e visits the windows in the order of ``randperm(n)`` drawn from a generator seeded by (seed, e), in
global batches of B (the last partial batch is dropped, so every step sees exactly B samples). Global batch
k of epoch e is ``perm[k*B : (k+1)*B]``; rank r of W takes the contiguous slice ``[r*B/W : (r+1)*B/W]`` of
it, so the union over ranks is the single-process batch. The order is a pure function of (seed, epoch,
batch), so resuming needs only the (epoch, batch) position, and it does not depend on the worker count.
"""
from __future__ import annotations

import hashlib
from typing import Iterator

import torch
from torch.utils.data import Sampler


def derive_seed(seed: int, *parts: object) -> int:
    """A 63-bit seed for one named random stream, stable across processes and Python versions."""
    text = ":".join(str(p) for p in (seed, *parts))
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


class GlobalBatchSampler(Sampler[list[int]]):
    """Yields this rank's index lists for epoch ``epoch``, starting at global batch ``start``."""

    def __init__(self, num_samples: int, global_batch: int, seed: int, epoch: int, start: int = 0,
                 rank: int = 0, world: int = 1):
        if global_batch % world:
            raise ValueError(f"global batch {global_batch} does not split evenly over {world} processes")
        if num_samples < global_batch:
            raise ValueError(f"the dataset has {num_samples} windows, fewer than one batch of {global_batch}")
        self.n, self.batch, self.seed, self.epoch, self.start = num_samples, global_batch, seed, epoch, start
        self.local = global_batch // world
        self.offset = rank * self.local

    @staticmethod
    def batches_per_epoch(num_samples: int, global_batch: int) -> int:
        return num_samples // global_batch

    def permutation(self) -> torch.Tensor:
        g = torch.Generator().manual_seed(derive_seed(self.seed, "epoch", self.epoch))
        return torch.randperm(self.n, generator=g)

    def __len__(self) -> int:
        return max(self.batches_per_epoch(self.n, self.batch) - self.start, 0)

    def __iter__(self) -> Iterator[list[int]]:
        perm = self.permutation()
        for k in range(self.start, self.batches_per_epoch(self.n, self.batch)):
            lo = k * self.batch + self.offset
            yield perm[lo: lo + self.local].tolist()
