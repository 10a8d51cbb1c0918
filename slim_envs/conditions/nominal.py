"""``nominal``: the scene as designed (no edits)."""
from __future__ import annotations

from slim_envs.conditions.base import Condition
from slim_envs.registry import register_condition

NOMINAL = register_condition(Condition("nominal", "the scene as designed"))
