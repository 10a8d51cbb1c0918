"""The vocabulary of the experts' plan tables: a phase (one row), a round (a table bound to one episode's
values), and the small reusable targets and exit tests the rows are written with.

A target maps the present moment (``Now``) to a tool pose ``(position, quaternion)``; an exit test maps it
to "this phase is finished". Both are evaluated lazily, every step, on that step's observation: what a
target freezes (``held``) is frozen at the step it is first asked for, which is the first step of the
first phase that uses it. A task's own geometry (where its object is grasped, where it is put) is written
as named targets in the task's expert file; the rows only combine them.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable

import numpy as np

Pose = tuple[np.ndarray, np.ndarray]   # tool centre position, tool quaternion (w, x, y, z)


@dataclasses.dataclass(frozen=True)
class Phase:
    """One row of a plan table: move toward ``target`` with the gripper commanded to ``gripper`` until
    ``until`` holds or ``max_steps`` steps have passed, at ``speed`` (a fraction of the maximum step)."""
    name: str
    target: Callable[["Now"], Pose]
    gripper: float
    until: Callable[["Now"], bool]
    max_steps: int
    speed: float = 1.0
    round: "Round | None" = None   # set when a round binds the row (``Round.phases``)


@dataclasses.dataclass(frozen=True)
class Round:
    """A plan table bound to the values of one episode (its seeded draws, the objects it acts on): what
    the table's targets read through ``Now.values``. ``label`` names the round's phases ``label:name``;
    ``memo`` prefixes the keys its frozen targets are kept under, so two rounds of one table (or a table
    planned again) freeze their own."""
    table: tuple[Phase, ...]
    values: Any
    label: str = ""
    memo: str = ""

    def phases(self) -> list[Phase]:
        prefix = f"{self.label}:" if self.label else ""
        return [dataclasses.replace(row, name=prefix + row.name, round=self) for row in self.table]


@dataclasses.dataclass(frozen=True)
class Now:
    """What targets and exit tests read at one step: the expert, this step's observation, the phase."""
    expert: Any               # the ScriptedExpert playing the table (base.py imports this module, not back)
    obs: dict
    phase: Phase

    @property
    def values(self) -> Any:
        return self.phase.round.values

    @property
    def priv(self) -> dict:
        return self.obs["privileged"]

    def tcp(self) -> Pose:
        return self.expert.tcp(self.obs)

    def target(self) -> Pose:
        return self.phase.target(self)

    def hold(self, key: str, fn: Callable[["Now"], Any]) -> Any:
        """``fn``'s value the first time this round asks for ``key``, the same value ever after."""
        return self.expert.hold(self.obs, self.phase.round.memo + key, lambda _obs: fn(self))


# ---------------------------------------------------------------------------- values
def drawn(name: str) -> Callable[[Now], Any]:
    """The round's value ``name`` (a seeded draw, or something chosen when the round was planned)."""
    return lambda now: getattr(now.values, name)


def _value(x, now: Now):
    return x(now) if callable(x) else x


# ---------------------------------------------------------------------------- targets
def tcp(now: Now) -> Pose:
    """Where the tool is now."""
    return now.tcp()


def held(key: str, target: Callable[[Now], Pose]) -> Callable[[Now], Pose]:
    """``target`` frozen the first time it is asked for (so a moving object cannot drag it)."""
    return lambda now: now.hold(key, target)


def at_height(target: Callable[[Now], Pose], z) -> Callable[[Now], Pose]:
    """``target``'s xy and orientation at height ``z`` (a number or a ``drawn`` value)."""
    def pose(now: Now) -> Pose:
        point, quat = target(now)
        return np.array([point[0], point[1], _value(z, now)]), quat
    return pose


def raised(target: Callable[[Now], Pose], dz: float) -> Callable[[Now], Pose]:
    """``target`` moved ``dz`` up."""
    def pose(now: Now) -> Pose:
        point, quat = target(now)
        return point + np.array([0.0, 0.0, dz]), quat
    return pose


# ---------------------------------------------------------------------------- exit tests
def at_target(pos_tol: float | None = None) -> Callable[[Now], bool]:
    """The tool is at the phase's target: within ``pos_tol`` (default: the expert's) and its rotation
    tolerance."""
    return lambda now: now.expert.near(now.obs, now.target(), pos_tol)


def gripper_settled(min_steps: int) -> Callable[[Now], bool]:
    """The fingers have stopped moving, and the phase has lasted ``min_steps``."""
    return lambda now: now.expert.closure_settled(now.obs, min_steps=min_steps)


def tcp_above(z: float) -> Callable[[Now], bool]:
    return lambda now: now.tcp()[0][2] > z


def closure_below(closure: float) -> Callable[[Now], bool]:
    return lambda now: now.expert.gripper_closure(now.obs) < closure


def after_steps(n: int) -> Callable[[Now], bool]:
    """The phase has run ``n`` steps."""
    return lambda now: now.expert.phase_steps >= n


def both(first: Callable[[Now], bool], second: Callable[[Now], bool]) -> Callable[[Now], bool]:
    """``first`` and then ``second`` (not asked when ``first`` fails)."""
    return lambda now: first(now) and second(now)


def steady(key: str, test: Callable[[Now], bool], steps: int) -> Callable[[Now], bool]:
    """``test`` has held for ``steps`` steps in a row (counted under the round's ``key``)."""
    def done(now: Now) -> bool:
        memory, name = now.expert.memory, now.phase.round.memo + key
        memory[name] = memory.get(name, 0) + 1 if test(now) else 0
        return memory[name] >= steps
    return done
