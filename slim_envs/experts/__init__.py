"""Scripted experts, one file per task, behind one policy that dispatches on the task."""
from __future__ import annotations

import importlib

import numpy as np

from slim_envs.policies.base import Policy

_EXPERTS = {
    "carrot_in_bowl": "slim_envs.experts.carrot_in_bowl:CarrotInBowlExpert",
    "plate_stack": "slim_envs.experts.plate_stack:PlateStackExpert",
    "toast_to_plate": "slim_envs.experts.toast_to_plate:ToastToPlateExpert",
    "block_stack": "slim_envs.experts.block_stack:BlockStackExpert",
    "wipe_board": "slim_envs.experts.wipe_board:WipeBoardExpert",
}


def expert_class(task: str):
    if task not in _EXPERTS:
        raise ValueError(f"no scripted expert for task {task!r}; experts exist for: {', '.join(_EXPERTS)}")
    module, cls = _EXPERTS[task].split(":")
    return getattr(importlib.import_module(module), cls)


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
