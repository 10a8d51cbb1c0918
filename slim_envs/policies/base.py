"""The policy contract every policy (builtin, remote, learned, a user's own object) meets.

Required: ``reset(instruction) -> None`` and ``act(observation) -> np.ndarray`` of shape (H, 7): a chunk of
H actions, each in [-1, 1]^7 (see ``slim_envs.spec`` for what the 7 numbers mean). The runner executes the
first ``replan`` actions of every chunk open-loop before asking again.

Optional, each with the behaviour the runner gives a policy that lacks it:

- ``reset(instruction, seed=None)``: the episode's policy seed is passed only to a ``reset`` that declares
  a ``seed`` parameter (or ``**kwargs``); others are called with the instruction alone.
- ``close()``: released when the runner is done with the policy; missing means nothing to release.
- ``metadata() -> dict``: facts recorded in results (name, parameters, ...); missing means
  ``{"name": <class name>}``. It must be a JSON object of finite numbers, strings, lists and dicts: it is
  checked when the policy loads, before any episode, because results.json must be able to hold it.
- ``uses_privileged``: True when ``act`` reads ``observation["privileged"]``; results and the leaderboard
  record it, since such a policy is an oracle rather than a visuomotor policy. Missing means False.

Subclassing :class:`Policy` is optional. :func:`adapt` turns any object meeting the required part into
a :class:`ContractPolicy` with every optional part filled in, so the runner and the server call one
full interface and treat a duck-typed object exactly like a subclass.
"""
from __future__ import annotations

import abc
import inspect
import math
from typing import Any, Mapping

import numpy as np

from slim_envs.spec import ACTION_DIM, REAL_DTYPE_KINDS

REQUIRED_METHODS = ("reset", "act")


class PolicyError(ValueError):
    """A policy returned something the protocol cannot execute."""


class PolicyFailure(RuntimeError):
    """A policy call that failed in a way already described in full by the message (a timeout, a policy
    process that died or raised); the runner records ``describe()`` as the episode's error."""

    def describe(self) -> str:
        return f"{type(self).__name__}: {self}"


class PolicyMetadataError(ValueError):
    """A policy whose metadata() results.json could not hold."""


class Policy(abc.ABC):
    """Base class for policies; subclassing is optional (duck typing works), the contract is not."""

    #: True when ``act`` reads ``observation["privileged"]`` (scripted experts, oracles).
    uses_privileged: bool = False

    def metadata(self) -> dict[str, Any]:
        """Facts about the policy recorded in results (name, size, ...); see the module docstring."""
        return {"name": type(self).__name__, "uses_privileged": self.uses_privileged}

    @abc.abstractmethod
    def reset(self, instruction: str) -> None:
        """Start a new episode with the given language instruction (a subclass may add ``seed=None``)."""

    @abc.abstractmethod
    def act(self, observation: Mapping[str, Any]) -> np.ndarray:
        """Return a float32 chunk of shape (H, 7), H >= 1, every entry finite and in [-1, 1]."""

    def close(self) -> None:
        """Release resources (connections, processes). Safe to call twice."""


def validate_chunk(chunk: Any) -> np.ndarray:
    """Return ``chunk`` as float32 (H, 7) or raise PolicyError naming what is wrong.

    A single action of shape (7,) is accepted as a chunk of one. Non-finite values (NaN, inf) are an
    error; finite values outside [-1, 1] are clipped to it, however large (1e300 is a float64 that float32
    cannot hold: it is checked and clipped before the cast, so it becomes 1, not inf). In-range values
    pass unchanged, bit for bit.
    """
    try:
        raw = np.asarray(chunk)
    except (TypeError, ValueError) as exc:
        raise PolicyError(f"policy returned {type(chunk).__name__}, not an array of numbers: {exc}") from exc
    # Converting straight to float32 would drop an imaginary part (a warning at most) and parse strings
    # such as "0.5": neither is an action, so only integer and floating arrays are taken.
    if raw.dtype.kind not in REAL_DTYPE_KINDS:
        raise PolicyError(f"policy returned {type(chunk).__name__}, not an array of numbers: it holds "
                          f"{_KIND_NAMES.get(raw.dtype.kind, 'values')} (dtype {raw.dtype}); actions are real numbers")
    arr = raw.astype(np.float64)
    if arr.ndim == 1 and arr.shape[0] == ACTION_DIM:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != ACTION_DIM or arr.shape[0] < 1:
        raise PolicyError(f"policy returned an array of shape {arr.shape}; expected (H, {ACTION_DIM}) with H >= 1")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise PolicyError(f"policy returned a non-finite value {arr[tuple(bad)]} at chunk step {bad[0]}, dim {bad[1]}")
    return np.clip(arr, -1.0, 1.0).astype(np.float32)


_KIND_NAMES = {"c": "complex numbers", "b": "booleans", "U": "text", "S": "bytes", "O": "Python objects",
               "V": "structured records", "M": "dates", "m": "time spans"}


def accepts_seed(reset: Any) -> bool:
    """Whether ``reset`` declares a ``seed`` parameter or ``**kwargs``: the one place the optional part of
    the contract is read from a signature (calling and catching TypeError could not tell a missing
    parameter from a TypeError raised inside the policy's own reset)."""
    try:
        params = inspect.signature(reset).parameters.values()
    except (TypeError, ValueError):   # a C callable without a signature: call it the plain way
        return False
    return any((p.name == "seed" and p.kind is not p.POSITIONAL_ONLY) or p.kind is p.VAR_KEYWORD for p in params)


def check_metadata(meta: Any, source: str = "policy") -> dict[str, Any]:
    """``meta`` if results.json can hold it (a dict of finite numbers, text, lists, dicts), else
    PolicyMetadataError in one sentence naming the first value that cannot be stored."""
    if not isinstance(meta, dict):
        raise PolicyMetadataError(f"{source} metadata() returned {type(meta).__name__}; it must return a dict")
    problem = _unstorable(meta, "metadata")
    if problem:
        raise PolicyMetadataError(f"{source} metadata() cannot be stored in results.json: {problem}")
    return meta


def _unstorable(value: Any, path: str) -> str | None:
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                return f"{path} has the key {key!r} of type {type(key).__name__} (keys must be strings)"
            found = _unstorable(item, f"{path}[{key!r}]")
            if found:
                return found
        return None
    if isinstance(value, (list, tuple)):
        return next((p for i, item in enumerate(value) if (p := _unstorable(item, f"{path}[{i}]"))), None)
    if isinstance(value, float) and not math.isfinite(value):
        return f"{path} is {value} (JSON has no NaN or infinity)"
    if value is None or isinstance(value, (bool, int, float, str)):
        return None
    return f"{path} is a {type(value).__name__} (use numbers, strings, lists and dicts)"


class ContractPolicy:
    """A policy with every optional part of the contract filled in; see the module docstring."""

    def __init__(self, policy: Any, source: str = "policy") -> None:
        missing = [m for m in REQUIRED_METHODS if not callable(getattr(policy, m, None))]
        if missing:
            raise TypeError(f"{source} produced a {type(policy).__name__}, which has no "
                            f"{' or '.join(m + '()' for m in missing)}; a policy needs reset() and act()")
        self.inner = policy
        self.source = source
        self._seeded = accepts_seed(policy.reset)

    @property
    def uses_privileged(self) -> bool:
        return bool(getattr(self.inner, "uses_privileged", False))

    def reset(self, instruction: str, seed: int | None = None) -> None:
        if seed is not None and self._seeded:
            self.inner.reset(instruction, seed=seed)
        else:
            self.inner.reset(instruction)

    def act(self, observation: Mapping[str, Any]) -> Any:
        return self.inner.act(observation)

    def metadata(self) -> dict[str, Any]:
        own = getattr(self.inner, "metadata", None)
        meta = own() if callable(own) else {"name": type(self.inner).__name__}
        return check_metadata(meta, self.source)

    def close(self) -> None:
        own = getattr(self.inner, "close", None)
        if callable(own):
            own()


def adapt(policy: Any, source: str = "policy") -> ContractPolicy:
    """``policy`` behind the full contract (a ContractPolicy is returned as it is)."""
    return policy if isinstance(policy, ContractPolicy) else ContractPolicy(policy, source)
