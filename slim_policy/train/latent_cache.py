"""Stage-2 view latents of a frozen encoder, computed once per augmentation draw and kept in RAM.

Why: with ``freeze_vision`` the encoder's output for a window depends only on its views and their
augmentation, so an epoch need not run the encoder again. ``latent_draws`` D fixes D augmentation draws
per window (shift offsets and photometric factors from (seed, draw), for every window at once); epoch e
reads draw e % D, so the encoder runs D times over the data in the whole run instead of once per epoch.
The encoder was a third of a Stage-2 step on the cpu preset, and its backward pass another third.

A draw is built in one pass in window order, in chunks of ``CHUNK`` windows: its bits then depend on
neither the batch a window comes in, nor the number of data-parallel processes (each builds the whole
draw), nor a resume (a resumed run builds it again, identically). Latents are stored in float16: the
cpu preset's 144,529 windows x 34 tokens x 128 channels are 1.26 GB per draw.
"""
from __future__ import annotations

from typing import Callable, Sequence

import torch

from slim_envs.progress import progress_bar
from slim_policy.train.augment import jitter_factors, photometric, random_shift, shift_offsets
from slim_policy.train.sampler import derive_seed
from slim_policy.vision import preprocess

CHUNK = 64            # windows per encoder call: larger batches ran slower per window on one core
STORE_DTYPE = torch.float16


class LatentCache:
    """``latents(draw, indices)`` -> (b, Nc, Dv) float32 latents of those windows under augmentation ``draw``."""

    def __init__(self, dataset, encode: Callable[[torch.Tensor], torch.Tensor], views: Sequence[str],
                 image_size: int, draws: int, seed: int, shift_pad: int = 0,
                 color_jitter: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0), quiet: bool = False):
        if draws < 1:
            raise ValueError(f"a latent cache needs >= 1 draw, got {draws}")
        self.dataset, self.encode, self.views = dataset, encode, tuple(views)
        self.image_size, self.draws, self.seed = image_size, draws, seed
        self.shift_pad, self.color_jitter, self.quiet = shift_pad, tuple(color_jitter), quiet
        self._store: dict[int, torch.Tensor] = {}

    def latents(self, draw: int, indices: torch.Tensor) -> torch.Tensor:
        if not 0 <= draw < self.draws:
            raise ValueError(f"draw {draw} out of range (0..{self.draws - 1})")
        if draw not in self._store:
            self._store[draw] = self._build(draw)
        return self._store[draw][indices.long()].float()

    def augmentation(self, draw: int) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """(shift offsets (N, V, 2) or None, photometric factors (N, V, 4) or None) of every window in ``draw``."""
        n, v = len(self.dataset), len(self.views)
        g = torch.Generator().manual_seed(derive_seed(self.seed, "latent-draw", draw))
        offsets = shift_offsets(n, v, self.shift_pad, g) if self.shift_pad else None
        factors = jitter_factors(n, v, self.color_jitter, g) if any(self.color_jitter) else None
        return offsets, factors

    @torch.no_grad()
    def _build(self, draw: int) -> torch.Tensor:
        n = len(self.dataset)
        offsets, factors = self.augmentation(draw)
        store = None
        chunks = range(0, n, CHUNK)
        for lo in progress_bar(chunks, desc=f"latent draw {draw}", disable=self.quiet, leave=False):
            hi = min(lo + CHUNK, n)
            samples = [self.dataset[i] for i in range(lo, hi)]
            raw = torch.stack([torch.stack([s[view] for view in self.views]) for s in samples])   # (b, V, S, S, 3)
            images = preprocess(raw, self.image_size)                                       # (b, V, 3, S, S)
            if offsets is not None:
                images = random_shift(images, offsets[lo:hi], self.shift_pad)
            if factors is not None:
                images = photometric(images, factors[lo:hi])
            latent = self.encode(images)                                                    # (b, Nc, Dv)
            if store is None:
                store = torch.empty((n, *latent.shape[1:]), dtype=STORE_DTYPE)
            store[lo:hi] = latent.to(STORE_DTYPE)
        return store
