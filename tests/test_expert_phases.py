"""The plan tables and the loop that plays them (slim_envs/experts/phases.py, base.py), on observations
written by hand: rows run in order until their exit test or step budget, frozen targets stay frozen, rounds
of one table keep their own, and every task's tables are well formed."""
from __future__ import annotations

import importlib

import numpy as np
import pytest

from slim_envs import protocol
from slim_envs.experts.base import CLOSE, DOWN_QUAT, OPEN, ScriptedExpert
from slim_envs.experts.phases import (
    Now, Phase, Round, after_steps, at_height, drawn, held, raised, tcp, tcp_above,
)

START = np.array([0.4, 0.0, 0.2])
RISE = 0.05


def observation(pos=START, closure=0.0) -> dict:
    return {"privileged": {"proprio": np.concatenate([pos, DOWN_QUAT, [closure]])}}


START_POSE = held("start", tcp)
TABLE = (
    Phase("wait", START_POSE, CLOSE, after_steps(3), 10),
    Phase("rise", raised(START_POSE, RISE), OPEN, tcp_above(START[2] + RISE / 2), 2),
)


class TwoRounds(ScriptedExpert):
    def plan(self, obs):
        return [Round(TABLE, None, label="first", memo="1/"), Round(TABLE, None, label="second", memo="2/")]


def play(expert, observations) -> list[tuple[str, np.ndarray]]:
    out = []
    for obs in observations:
        action = expert.act(obs)
        out.append((expert.phase_name, action[0]))
    return out


def test_rows_run_in_order_until_their_exit_or_budget():
    expert = TwoRounds(seed=0)
    expert.reset("")
    steps = play(expert, [observation()] * 11)
    names = [name for name, _ in steps]
    assert names == ["first:wait"] * 3 + ["first:rise"] * 2 + ["second:wait"] * 3 + ["second:rise"] * 2 + ["done"]
    grippers = [float(a[6]) for _, a in steps]
    assert grippers == [CLOSE] * 3 + [OPEN] * 2 + [CLOSE] * 3 + [OPEN] * 2 + [OPEN]
    assert np.all(steps[0][1][:6] == 0.0)                     # already at the frozen start pose: no motion
    assert steps[3][1][2] > 0.5                               # the rise moves up
    assert np.all(steps[-1][1][:6] == 0.0)                    # done: the last gripper command, no motion


def test_a_held_target_is_frozen_per_round_when_first_asked_for():
    expert = TwoRounds(seed=0)
    expert.reset("")
    moved = START + np.array([0.1, 0.0, 0.0])
    play(expert, [observation()] + [observation(moved)] * 6)
    first, _ = expert.memory["1/start"]
    second, _ = expert.memory["2/start"]
    assert np.array_equal(first, START)        # frozen at the first step, not dragged by the later poses
    assert np.array_equal(second, moved)       # the second round froze its own, when it began


def test_a_drawn_value_is_read_from_the_round():
    class Values:
        approach_z = 0.3
    row = Phase("up", at_height(tcp, drawn("approach_z")), OPEN, after_steps(1), 1)
    bound = Round((row,), Values()).phases()[0]
    expert = TwoRounds(seed=0)
    point, _ = bound.target(Now(expert, observation(), bound))
    assert np.array_equal(point, [START[0], START[1], 0.3])


def _tables(task: str) -> list[tuple[str, tuple]]:
    module = importlib.import_module(f"slim_envs.experts.{task}")
    return [(name, value) for name, value in vars(module).items()
            if isinstance(value, tuple) and value and all(isinstance(row, Phase) for row in value)]


@pytest.mark.parametrize("task", protocol.TASKS)
def test_every_task_plans_with_well_formed_tables(task):
    tables = _tables(task)
    assert tables, f"slim_envs/experts/{task}.py has no plan table"
    for name, table in tables:
        names = [row.name for row in table]
        assert len(set(names)) == len(names), f"{task}.{name}: phase names repeat"
        for row in table:
            assert row.max_steps >= 1 and 0.0 < row.speed <= 1.0, f"{task}.{name}.{row.name}"
            assert -1.0 <= row.gripper <= 1.0 and callable(row.target) and callable(row.until)
            assert row.round is None, f"{task}.{name}.{row.name}: a table row is bound only by a Round"
