"""The protocol's conditions: nominal plus visual perturbations (see ``base.Condition``)."""
from __future__ import annotations

from slim_envs.conditions.base import Condition
from slim_envs.protocol import CONDITIONS, check_name

NOMINAL = Condition("nominal", "the scene as designed")

_REGISTRY: dict[str, Condition] = {"nominal": NOMINAL}


def _register_builtin() -> None:
    from slim_envs.conditions.background import BACKGROUND
    from slim_envs.conditions.distractor import DISTRACTOR
    from slim_envs.conditions.lighting import LIGHTING
    for condition in (BACKGROUND, LIGHTING, DISTRACTOR):
        _REGISTRY[condition.name] = condition


def register(condition: Condition) -> Condition:
    _REGISTRY[condition.name] = condition
    return condition


def available_conditions() -> tuple[str, ...]:
    if len(_REGISTRY) == 1:
        _register_builtin()
    return tuple(name for name in CONDITIONS if name in _REGISTRY)


def get_condition(name: str | Condition) -> Condition:
    if isinstance(name, Condition):
        return name
    available_conditions()
    check_name("condition", name, available_conditions())
    return _REGISTRY[name]
