"""The tasks: one file per task (``slim_envs/tasks/<id>.py``), which registers its class
(``@register_task(id)``, ``slim_envs.registry``); a task exists once its file does."""
from __future__ import annotations

from slim_envs.registry import TASKS


def available_tasks() -> tuple[str, ...]:
    return TASKS.available()


def get_task_class(task: str):
    return TASKS.get(task)
