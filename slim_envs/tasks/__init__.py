"""Task registry: one file per task (``slim_envs/tasks/<id>.py``); a task exists once its file does."""
from __future__ import annotations

import importlib
import importlib.util

from slim_envs.protocol import TASKS, check_name

_TASK_CLASSES = {
    "carrot_in_bowl": "slim_envs.tasks.carrot_in_bowl:CarrotInBowl",
    "plate_stack": "slim_envs.tasks.plate_stack:PlateStack",
    "toast_to_plate": "slim_envs.tasks.toast_to_plate:ToastToPlate",
    "block_stack": "slim_envs.tasks.block_stack:BlockStack",
    "wipe_board": "slim_envs.tasks.wipe_board:WipeBoard",
}


def available_tasks() -> tuple[str, ...]:
    return tuple(t for t in TASKS if importlib.util.find_spec(_TASK_CLASSES[t].split(":")[0]) is not None)


def get_task_class(task: str):
    check_name("task", task, available_tasks())
    module, cls = _TASK_CLASSES[task].split(":")
    return getattr(importlib.import_module(module), cls)
