"""Scripted experts, one file per task (``slim_envs/experts/<task>.py``, registered there with
``@register_expert(task)``), behind one policy that dispatches on the task. Each writes its plan as a table
of phases (``phases.py``) that one loop plays (``base.py``)."""
from __future__ import annotations

import numpy as np

from slim_envs.policies.base import Policy
from slim_envs.registry import EXPERTS


def expert_class(task: str):
    if not EXPERTS.exists(task):
        raise ValueError(f"no scripted expert for task {task!r}; experts exist for: {', '.join(EXPERTS.available())}")
    return EXPERTS.get(task)


class ExpertPolicy(Policy):
    """The scripted expert of whatever task the observation's ``privileged["task"]`` names."""

    uses_privileged = True

    def __init__(self, seed: int = 0):
        self._seed = int(seed)
        self._instruction = ""
        self._inner = None

    def metadata(self) -> dict:
        return {"name": "expert", "uses_privileged": True, "kind": "scripted"}

    def reset(self, instruction: str, seed: int | None = None) -> None:
        if seed is not None:
            self._seed = int(seed)
        self._instruction = instruction
        self._inner = None

    def act(self, observation) -> np.ndarray:
        if self._inner is None:
            task = str(observation["privileged"]["task"])
            self._inner = expert_class(task)(seed=self._seed)
            self._inner.reset(self._instruction)
        return self._inner.act(observation)
