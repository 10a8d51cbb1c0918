"""One registry per kind (tasks, their scripted experts, conditions, demo exporters), filled where each
thing is defined.

A task file registers its class (``@register_task("carrot_in_bowl")``), an expert file its expert
(``@register_expert("carrot_in_bowl")``), a condition file its condition
(``register_condition(BackgroundCondition("background", ...))``), an exporter file its export function
(``@register_exporter("lerobot")`` in ``slim_envs/demos/export/lerobot.py``). Each kind lives in one package and a
name's file is named after it (``slim_envs/tasks/<name>.py``), so a lookup imports only the file it needs
and listing what exists imports nothing. ``slim_envs.protocol.TASKS`` / ``CONDITIONS`` stay the protocol's
declared lists (the ranked grid); ``tests/test_registries.py`` checks the registries against them.

This module imports nothing of the package but the protocol: every file that registers can import it.
"""
from __future__ import annotations

import importlib
import importlib.util

from slim_envs import protocol


class Registry:
    """name -> registered object of one kind; ``package.<name>`` is the module that registers it."""

    def __init__(self, kind: str, package: str, declared: tuple[str, ...]):
        self.kind, self.package, self.declared = kind, package, declared
        self._entries: dict[str, object] = {}

    def register(self, name: str, obj):
        if name in self._entries and self._entries[name] is not obj:
            raise ValueError(f"{self.kind} {name!r} is registered twice ({self._entries[name]!r} and {obj!r})")
        self._entries[name] = obj
        return obj

    def _module(self, name: str) -> str:
        return f"{self.package}.{name}"

    def exists(self, name: str) -> bool:
        """Whether ``name``'s file exists (without importing it)."""
        return name.isidentifier() and importlib.util.find_spec(self._module(name)) is not None

    def available(self) -> tuple[str, ...]:
        """The declared names whose files exist, in the protocol's order, then any other registered name."""
        return tuple(n for n in self.declared if self.exists(n)) + tuple(
            sorted(n for n in self._entries if n not in self.declared))

    def get(self, name: str):
        if name not in self._entries:
            if not self.exists(name):
                raise ValueError(f"unknown {self.kind} {name!r}; valid {self.kind}s: {', '.join(self.available())}")
            importlib.import_module(self._module(name))
            if name not in self._entries:
                raise ValueError(f"{self._module(name)} does not register a {self.kind} {name!r}; valid "
                                 f"{self.kind}s: {', '.join(self.available())}")
        return self._entries[name]

    def registered(self) -> dict[str, object]:
        """What was registered so far (the files imported so far)."""
        return dict(self._entries)


TASKS = Registry("task", "slim_envs.tasks", protocol.TASKS)
EXPERTS = Registry("expert", "slim_envs.experts", protocol.TASKS)
CONDITIONS = Registry("condition", "slim_envs.conditions", protocol.ALL_CONDITIONS)
#: the formats of ``slim-envs demos export`` (one file each under slim_envs/demos/export/)
EXPORT_FORMATS = ("lerobot", "robomimic")
EXPORTERS = Registry("export format", "slim_envs.demos.export", EXPORT_FORMATS)


def register_task(name: str):
    """Class decorator: ``@register_task("carrot_in_bowl")`` in ``slim_envs/tasks/carrot_in_bowl.py``."""
    def decorate(cls):
        if getattr(cls, "INFO", None) is None or cls.INFO.id != name:
            raise ValueError(f"{cls.__name__} registers as task {name!r} but its INFO.id differs")
        return TASKS.register(name, cls)
    return decorate


def register_expert(name: str):
    """Class decorator: ``@register_expert("carrot_in_bowl")`` in ``slim_envs/experts/carrot_in_bowl.py``."""
    def decorate(cls):
        if getattr(cls, "task_id", name) != name:
            raise ValueError(f"{cls.__name__} registers as the expert of {name!r} but its task_id is {cls.task_id!r}")
        return EXPERTS.register(name, cls)
    return decorate


def register_condition(condition):
    """Register a condition instance (data); returns it: ``BACKGROUND = register_condition(...)``."""
    return CONDITIONS.register(condition.name, condition)


def register_exporter(name: str):
    """Function decorator: ``@register_exporter("lerobot")`` on ``export(files, out, image_size,
    show_progress)`` in ``slim_envs/demos/export/lerobot.py``."""
    def decorate(fn):
        return EXPORTERS.register(name, fn)
    return decorate
