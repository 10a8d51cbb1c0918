"""Misbehaving policies for the runner's robustness tests (loaded by spec: tests.helpers.bad_policies:NAME)."""
from __future__ import annotations

import time

import numpy as np

from slim_envs.policies.base import Policy


class _Base(Policy):
    def reset(self, instruction: str) -> None:
        self.calls = 0


class Raises(_Base):
    def act(self, observation):
        raise RuntimeError("this policy always fails")


class ReturnsNaN(_Base):
    def act(self, observation):
        return np.full((4, 7), np.nan, np.float32)


class WrongShape(_Base):
    def act(self, observation):
        return np.zeros((4, 6), np.float32)


class Hangs(_Base):
    def act(self, observation):
        time.sleep(30)
        return np.zeros((1, 7), np.float32)


class FailsOnSecondCall(_Base):
    """Acts fine once, then raises: the episode has already stepped when the error comes."""

    def act(self, observation):
        self.calls += 1
        if self.calls > 1:
            raise ValueError("second call fails")
        return np.zeros((3, 7), np.float32)


def raises():
    return Raises()


def returns_nan():
    return ReturnsNaN()


def wrong_shape():
    return WrongShape()


def hangs():
    return Hangs()


def fails_on_second_call():
    return FailsOnSecondCall()


class SlowNoop(_Base):
    """A well-behaved but slow policy: 8-step no-op chunks, 50 ms per call (a server to kill mid-run)."""

    def act(self, observation):
        time.sleep(0.05)
        chunk = np.zeros((8, 7), np.float32)
        chunk[:, 6] = -1.0
        return chunk


def slow_noop():
    return SlowNoop()
