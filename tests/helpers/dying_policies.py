"""Policies that end their process or break the contract's edges, loaded by spec
(tests.helpers.dying_policies:NAME). Each dies on its first act, so an episode costs one reset."""
from __future__ import annotations

import ctypes
import os

import numpy as np

from slim_envs import protocol

TASK, CONDITION = "carrot_in_bowl", "nominal"


def _noop_chunk() -> np.ndarray:
    chunk = np.zeros((8, 7), np.float32)
    chunk[:, 6] = -1.0
    return chunk


class _Dies:
    """Duck-typed on purpose (no base class, no close, no metadata): the README's minimal contract."""

    def reset(self, instruction):
        pass

    def act(self, observation):
        self.die()

    def die(self):
        raise NotImplementedError


class Exits(_Dies):
    def die(self):
        os._exit(3)


class Segfaults(_Dies):
    def die(self):
        ctypes.string_at(0)   # reads address 0: SIGSEGV


class RaisesSystemExit(_Dies):
    def die(self):
        raise SystemExit(7)


class RaisesKeyboardInterrupt(_Dies):
    def die(self):
        raise KeyboardInterrupt


class ExitsOnTrialOne:
    """Holds still in every trial but trial 1, where it ends its process: the episode it shares a run
    (and, with two workers, a moment) with must still be recorded. It knows the trial from the episode's
    policy seed, which the runner passes to a reset that declares ``seed``."""

    def reset(self, instruction, seed=None):
        self.doomed = seed == protocol.policy_seed(TASK, 1, CONDITION)

    def act(self, observation):
        if self.doomed:
            os._exit(3)
        return _noop_chunk()


class MinimalNoop:
    """Only reset() and act(): no close, no metadata, no seed."""

    def reset(self, instruction):
        pass

    def act(self, observation):
        return _noop_chunk()


class _WithMetadata(MinimalNoop):
    META: dict = {}

    def metadata(self):
        return self.META


class ObjectMetadata(_WithMetadata):
    META = {"name": "object-metadata", "model": object()}


class NaNMetadata(_WithMetadata):
    META = {"name": "nan-metadata", "loss": float("nan")}


class ComplexActions(MinimalNoop):
    def act(self, observation):
        return _noop_chunk().astype(np.complex64) + 1j


class TextActions(MinimalNoop):
    def act(self, observation):
        return [["0.5"] * 7]


exits = Exits
segfaults = Segfaults
system_exit = RaisesSystemExit
keyboard_interrupt = RaisesKeyboardInterrupt
exits_on_trial_one = ExitsOnTrialOne
minimal_noop = MinimalNoop
object_metadata = ObjectMetadata
nan_metadata = NaNMetadata
complex_actions = ComplexActions
text_actions = TextActions
