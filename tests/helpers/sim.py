"""Small simulation helpers shared by the task tests (hand-placed states)."""
from __future__ import annotations

import numpy as np


def settle(env, steps: int, gripper: float = -1.0) -> dict:
    """Hold the arm still for ``steps`` control steps (or until the episode ends), gripper at ``gripper``
    (-1 open, +1 closed); returns the task's flags at the last step."""
    action = np.array([0, 0, 0, 0, 0, 0, gripper], np.float32)
    for _ in range(steps):
        if env.step(action).last():
            break
    return env.task.last_flags
