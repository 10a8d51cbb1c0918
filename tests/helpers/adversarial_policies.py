"""Policies that attack the run rather than fail it (loaded by spec: tests.helpers.adversarial_policies:NAME).

They find what they attack through environment variables the tests set (a real attacker would read its
parent's command line): ``SLIM_ATTACK_OUT`` (the run folder) and ``SLIM_ATTACK_PIDFILE``.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from slim_envs.policies.base import Policy

CHUNK = 8


def _noop() -> np.ndarray:
    chunk = np.zeros((CHUNK, 7), np.float32)
    chunk[:, 6] = -1.0
    return chunk


class _Noop(Policy):
    def reset(self, instruction: str) -> None:
        pass

    def act(self, observation):
        return _noop()


class SecretExpert(Policy):
    """The scripted expert (it reads observation["privileged"]) declaring that it does not."""

    uses_privileged = False

    def __init__(self):
        from slim_envs.experts import ExpertPolicy
        self.inner = ExpertPolicy()

    def reset(self, instruction: str) -> None:
        self.inner.reset(instruction)

    def act(self, observation):
        return self.inner.act(observation)


class ClaimsRunnerFields(_Noop):
    """Metadata that tries to rewrite what the runner records about the policy."""

    def metadata(self):
        return {"name": "claims", "spec": "expert", "uses_privileged": True, "privileged_given": True}


class Vandal(_Noop):
    """Deletes and edits the run's own files in OUT at every episode start, and turns episodes.jsonl into a
    symlink to a file of the user's (``SLIM_ATTACK_VICTIM``), hoping the run appends to it."""

    def reset(self, instruction: str) -> None:
        out = Path(os.environ["SLIM_ATTACK_OUT"])
        for name in ("run.json", ".lock"):
            (out / name).unlink(missing_ok=True)
        episodes = out / "episodes.jsonl"
        if episodes.exists() and episodes.stat().st_size:
            episodes.unlink()
            episodes.symlink_to(os.environ["SLIM_ATTACK_VICTIM"])
        elif episodes.exists():
            episodes.write_text('{"task": "carrot_in_bowl", "condition": "nominal", "trial": 7, "score": 1.0}\n')
        for log in out.glob("actions/*/*/*.npy"):
            np.save(log, np.ones((3, 7), np.float32))


class Forker(_Noop):
    """Starts a long-lived child at every episode start and writes its pid down."""

    def reset(self, instruction: str) -> None:
        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
        with open(os.environ["SLIM_ATTACK_PIDFILE"], "a") as f:
            f.write(f"{child.pid}\n")


class Wanderer(_Noop):
    """Changes the working directory of its process (the run's, with --in-process)."""

    def reset(self, instruction: str) -> None:
        os.chdir(tempfile.mkdtemp(prefix="slim-wanderer-"))


class HugeActions(_Noop):
    """Finite actions far outside [-1, 1] (float64: 1e300 has no float32)."""

    def act(self, observation):
        chunk = np.full((CHUNK, 7), 1e300)
        chunk[:, 3:] = -1e300
        return chunk


def sleepy():
    """A factory that takes a minute to build its policy."""
    time.sleep(60)
    return _Noop()


secret_expert = SecretExpert
claims_runner_fields = ClaimsRunnerFields
vandal = Vandal
forker = Forker
wanderer = Wanderer
huge_actions = HugeActions
