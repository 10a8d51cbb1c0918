"""The conditions: nominal plus visual perturbations (see ``base.Condition``), one file per condition
(``slim_envs/conditions/<name>.py``), which registers it (``register_condition``, ``slim_envs.registry``)."""
from __future__ import annotations

from slim_envs.conditions.base import Condition
from slim_envs.registry import CONDITIONS


def register(condition: Condition) -> Condition:
    """Register a condition defined outside this package (its name must be new)."""
    return CONDITIONS.register(condition.name, condition)


def available_conditions() -> tuple[str, ...]:
    return CONDITIONS.available()


def get_condition(name: str | Condition) -> Condition:
    if isinstance(name, Condition):
        return name
    return CONDITIONS.get(name)
