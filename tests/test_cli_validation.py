"""Bad arguments are refused at the edge in one sentence, before any work: the real CLI and make()."""
from __future__ import annotations

import socket

import numpy as np
import pytest

from tests.helpers.cli import CELL, run_cli


def _refused(run, *words):
    assert run.returncode == 2, (run.returncode, run.stderr[-2000:])
    err = run.stderr.strip().splitlines()
    assert "Traceback" not in run.stderr and all(w in err[-1] for w in words), err
    return err[-1]


@pytest.mark.parametrize("args, words", [
    (["--policy-timeout", "nan"], ["--policy-timeout", "finite"]),
    (["--policy-timeout", "-1"], ["--policy-timeout", "finite"]),
    (["--policy-timeout", "inf"], ["--policy-timeout", "finite"]),
    (["--workers", "-3"], ["--workers", ">= 1"]),
    (["--workers", "0"], ["--workers", ">= 1"]),
    (["--trials", "0"], ["--trials", ">= 1"]),
    (["--replan", "1.5"], ["--replan", "integer"]),
])
def test_eval_refuses_bad_numbers(tmp_path, args, words):
    _refused(run_cli("eval", "--policy", "noop", *CELL, "--out", tmp_path, *args), *words)
    assert not any(tmp_path.iterdir())   # refused before the output directory was touched


@pytest.mark.parametrize("args, words", [
    (["--size", "0"], ["--size", "at least 16"]),
    (["--size", "600"], ["--size", "at most 480"]),
    (["--trial", "-1"], ["--trial", ">= 0"]),
])
def test_render_refuses_bad_numbers(tmp_path, args, words):
    _refused(run_cli("render", "--task", "carrot_in_bowl", "--out", tmp_path / "x.png", *args), *words)


def test_serve_policy_refuses_a_port_out_of_range():
    _refused(run_cli("serve-policy", "noop", "--port", "99999"), "--port", "65535")


def test_serve_policy_refuses_a_busy_port_in_one_sentence():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        line = _refused(run_cli("serve-policy", "noop", "--port", port, timeout=60), f"127.0.0.1:{port}")
    assert "another process is listening there" in line


@pytest.mark.parametrize("trial", [-1, 1.5, 1e30, float("nan"), True, 0.0, "0"])
def test_make_takes_integer_trials_from_zero_only(trial):
    import slim_envs
    with pytest.raises(ValueError, match="trial must be an integer >= 0"):
        slim_envs.make("carrot_in_bowl", trial=trial)


def test_a_numpy_integer_trial_is_the_same_trial():
    from slim_envs import protocol
    assert protocol.check_trial(np.int64(3)) == 3 and type(protocol.check_trial(np.int64(3))) is int


@pytest.mark.parametrize("action, words", [
    (np.zeros(7, np.complex64) + 1j, "complex64"),
    (np.array(["0.5"] * 7), "<U3"),
    (np.zeros(7, bool), "bool"),
])
def test_env_actions_must_be_real_numbers(action, words):
    from slim_envs.env import validate_action
    with pytest.raises(ValueError, match=words):
        validate_action(action)


@pytest.mark.parametrize("chunk, words", [
    (np.zeros((2, 7), np.complex128), "complex numbers"),
    ([["0.5"] * 7], "text"),
])
def test_policy_chunks_must_be_real_numbers(chunk, words):
    from slim_envs.policies.base import PolicyError, validate_chunk
    with pytest.raises(PolicyError, match=words):
        validate_chunk(chunk)
