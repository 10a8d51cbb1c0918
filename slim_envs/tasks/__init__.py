"""Task registry: one file per task, registered by id."""
from __future__ import annotations

import importlib

from slim_envs.protocol import TASKS, check_name

# id -> "module:Class"; a task exists once its file is here.
_TASK_CLASSES = {
    "carrot_in_bowl": "slim_envs.tasks.carrot_in_bowl:CarrotInBowl",
}


def available_tasks() -> tuple[str, ...]:
    return tuple(t for t in TASKS if t in _TASK_CLASSES)


def get_task_class(task: str):
    check_name("task", task, available_tasks())
    module, cls = _TASK_CLASSES[task].split(":")
    return getattr(importlib.import_module(module), cls)
