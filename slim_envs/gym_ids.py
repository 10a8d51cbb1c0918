"""Gymnasium ids after ``import slim_envs``, without making ``import slim_envs`` import Gymnasium.

``gymnasium.make("SlimBench/carrot_in_bowl-nominal-v2")`` must work once slim_envs is imported, as
LeRobot's gym packages and ManiSkill register theirs on import. Registering needs Gymnasium and each
task's horizon (its class, hence MuJoCo): seconds that the command line and dm_env users should not pay.
So the ids are registered when both packages are loaded: at once if Gymnasium already is, else right
after its own import finishes (a one-shot import hook, removed after use).
"""
from __future__ import annotations

import importlib.abc
import importlib.util
import sys
import warnings

GYMNASIUM = "gymnasium"
GYM_ENV = "slim_envs.gym_env"


def _register() -> None:
    module = sys.modules.get(GYM_ENV)
    if module is not None and not hasattr(module, "register_all"):
        # ``import slim_envs.gym_env`` imports Gymnasium at its top, so the hook fires before gym_env has
        # defined what it registers with; gym_env registers the ids itself at its end.
        return
    try:
        from slim_envs.gym_env import register_all   # local: needs gymnasium and the task classes
        register_all()
    except Exception as exc:   # noqa: BLE001 - a broken optional stack must not break `import gymnasium`
        warnings.warn(f"slim_envs could not register its Gymnasium ids ({type(exc).__name__}: {exc}); "
                      "slim_envs.make_gym still works", RuntimeWarning, stacklevel=2)


class _AfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds nothing itself: wraps Gymnasium's own loader so that the ids are registered after it ran."""

    def find_spec(self, name, path=None, target=None):
        if name != GYMNASIUM:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        loader_exec = spec.loader.exec_module

        def exec_module(module):
            loader_exec(module)
            _register()
        spec.loader.exec_module = exec_module
        return spec


def install() -> None:
    """Register the ids now if Gymnasium is loaded, else when it is."""
    if GYMNASIUM in sys.modules:
        _register()
    elif not any(isinstance(f, _AfterGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterGymnasium())
