"""The policy contract every policy (builtin, remote, learned) meets.

A policy is anything with ``reset(instruction) -> None`` and ``act(observation) -> np.ndarray`` of shape
(H, 7): a chunk of H actions, each in [-1, 1]^7 (see ``slim_envs.spec`` for what the 7 numbers mean).
The runner executes the first ``replan`` actions of every chunk open-loop before asking again.

``uses_privileged`` says whether the policy reads ``observation["privileged"]``; results and the
leaderboard record it, since such a policy is an oracle rather than a visuomotor policy.
"""
from __future__ import annotations

import abc
from typing import Any, Mapping

import numpy as np

from slim_envs.spec import ACTION_DIM


class PolicyError(ValueError):
    """A policy returned something the protocol cannot execute."""


class Policy(abc.ABC):
    """Base class for policies; subclassing is optional (duck typing works), the contract is not."""

    #: True when ``act`` reads ``observation["privileged"]`` (scripted experts, oracles).
    uses_privileged: bool = False

    def metadata(self) -> dict[str, Any]:
        """Facts about the policy recorded in results (name, size, ...). Must be JSON-serialisable."""
        return {"name": type(self).__name__, "uses_privileged": self.uses_privileged}

    @abc.abstractmethod
    def reset(self, instruction: str) -> None:
        """Start a new episode with the given language instruction."""

    @abc.abstractmethod
    def act(self, observation: Mapping[str, Any]) -> np.ndarray:
        """Return a float32 chunk of shape (H, 7), H >= 1, every entry finite and in [-1, 1]."""

    def close(self) -> None:
        """Release resources (connections, processes). Safe to call twice."""


def validate_chunk(chunk: Any) -> np.ndarray:
    """Return ``chunk`` as float32 (H, 7) or raise PolicyError naming what is wrong.

    A single action of shape (7,) is accepted as a chunk of one. Values are NOT silently clipped when
    non-finite: NaN/inf is an error; finite values outside [-1, 1] are clipped by the environment.
    """
    try:
        arr = np.asarray(chunk, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise PolicyError(f"policy returned {type(chunk).__name__}, not an array of numbers: {exc}") from exc
    if arr.ndim == 1 and arr.shape[0] == ACTION_DIM:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != ACTION_DIM or arr.shape[0] < 1:
        raise PolicyError(f"policy returned an array of shape {arr.shape}; expected (H, {ACTION_DIM}) with H >= 1")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise PolicyError(f"policy returned a non-finite value {arr[tuple(bad)]} at chunk step {bad[0]}, dim {bad[1]}")
    return arr
