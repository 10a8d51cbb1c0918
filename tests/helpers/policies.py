"""Small policies with known, checkable behaviour; importable by spec (tests.helpers.policies:NAME)."""
from __future__ import annotations

import threading
from typing import Any, Mapping

import numpy as np

from slim_envs.policies.base import Policy

# Values chosen to catch any float conversion on the wire: non-representable decimals, the [-1, 1] ends,
# a subnormal and a negative zero.
CHUNK = np.array([[1 / 3, -1.0, 1.0, 0.1, -0.7, 1e-40, -0.0],
                  [0.25, 0.5, -0.125, 2 / 7, -2 / 3, 0.0, 0.9999999]], dtype=np.float32)


class EchoPolicy(Policy):
    """Returns CHUNK and keeps every reset and observation it saw."""

    def __init__(self, name: str = "echo") -> None:
        self.name = name
        self.resets: list[str] = []
        self.observations: list[dict[str, Any]] = []
        self.closed = 0

    def metadata(self) -> dict[str, Any]:
        return {**super().metadata(), "name": self.name}

    def reset(self, instruction: str) -> None:
        self.resets.append(instruction)

    def act(self, observation: Mapping[str, Any]) -> np.ndarray:
        self.observations.append(dict(observation))
        if observation.get("instruction") == "explode":
            raise ValueError("boom: the policy exploded on purpose")
        if observation.get("instruction") == "nan":
            return np.full((2, 7), np.nan, dtype=np.float32)
        return CHUNK.copy()

    def close(self) -> None:
        self.closed += 1


class PrivilegedEchoPolicy(EchoPolicy):
    uses_privileged = True


class HangingPolicy(EchoPolicy):
    """act() blocks until ``release`` is set (at most 10 s), like a stuck model."""

    def __init__(self) -> None:
        super().__init__("hanging")
        self.release = threading.Event()

    def act(self, observation: Mapping[str, Any]) -> np.ndarray:
        self.release.wait(10.0)
        return CHUNK.copy()


class CountingFactory:
    """A policy factory that remembers every policy it built (one per connection)."""

    def __init__(self) -> None:
        self.built: list[EchoPolicy] = []

    def __call__(self) -> EchoPolicy:
        self.built.append(EchoPolicy(f"echo-{len(self.built)}"))
        return self.built[-1]


def make_echo() -> EchoPolicy:
    return EchoPolicy("made-by-factory")


def make_seeded(seed: int = 0) -> EchoPolicy:
    return EchoPolicy(f"seeded-{seed}")


def not_a_policy() -> int:
    return 42


def from_spec(text: str, seed: int = 0) -> EchoPolicy:
    """What an entry-point factory looks like: gets the text after 'PREFIX:'."""
    return EchoPolicy(f"entry:{text}:seed={seed}")
