"""Baseline policies that need no model: ``random`` and ``noop``.

Seeding of RandomPolicy (why it is built this way): an episode's actions must be a function of that
episode's seed alone, so a trial scores the same whether it runs first, last, alone or in another worker.
Every ``reset`` therefore builds a fresh ``numpy.random.Generator`` (PCG64) from a SeedSequence of

    (policy seed, episode seed)                    when reset(instruction, seed=...) is given a seed
    (policy seed, sha256(instruction)[:16 bytes])  otherwise

and nothing carries over between episodes. The runner should pass the episode's documented policy seed
(``slim_envs.protocol.stable_seed("policy", task, trial, condition)``) so that trials of one task, which
share an instruction, still get different random actions. ``act`` before any ``reset`` draws from the
stream of reset("").
"""
from __future__ import annotations

import hashlib
from typing import Any, Mapping

import numpy as np

from slim_envs.policies.base import Policy
from slim_envs.spec import ACTION_DIM

GRIPPER_OPEN = -1.0


def _instruction_key(instruction: str) -> list[int]:
    """A process-independent integer key for an instruction (Python's hash() is salted per process)."""
    digest = hashlib.sha256(instruction.encode("utf-8")).digest()[:16]
    return [int.from_bytes(digest[i:i + 4], "little") for i in range(0, 16, 4)]


class RandomPolicy(Policy):
    """Chunks of ``horizon`` actions drawn uniformly from [-1, 1)^7, reproducible per episode seed."""

    def __init__(self, seed: int = 0, horizon: int = 8) -> None:
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.seed = int(seed)
        self.horizon = int(horizon)
        self.reset("")

    def metadata(self) -> dict[str, Any]:
        return {**super().metadata(), "name": "random", "seed": self.seed, "horizon": self.horizon}

    def reset(self, instruction: str, seed: int | None = None) -> None:
        # The two key shapes differ in their leading tag, so an episode seed can never collide with an
        # instruction digest.
        key = [1, int(seed)] if seed is not None else [0, *_instruction_key(instruction)]
        self._rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, *key])))

    def act(self, observation: Mapping[str, Any]) -> np.ndarray:
        return self._rng.uniform(-1.0, 1.0, size=(self.horizon, ACTION_DIM)).astype(np.float32)


class NoopPolicy(Policy):
    """Holds the arm still with the gripper open: the floor every learned policy should beat."""

    def __init__(self, horizon: int = 8) -> None:
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.horizon = int(horizon)

    def metadata(self) -> dict[str, Any]:
        return {**super().metadata(), "name": "noop", "horizon": self.horizon}

    def reset(self, instruction: str) -> None:
        """Stateless: nothing to reset."""

    def act(self, observation: Mapping[str, Any]) -> np.ndarray:
        chunk = np.zeros((self.horizon, ACTION_DIM), dtype=np.float32)
        chunk[:, -1] = GRIPPER_OPEN
        return chunk
