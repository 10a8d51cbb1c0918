"""The validation split: held-out trials of their own seed stream, run by the same runner, refused by the board."""
from __future__ import annotations

import json

import pytest

from slim_envs import protocol
from slim_envs.cli import main as cli_main
from slim_envs.env import make
from slim_envs.evaluation.runner import EvalConfig, run_eval
from slim_envs.leaderboard.validate import SubmissionError, validate_results

TASK = "carrot_in_bowl"


def test_val_seeds_are_a_stream_of_their_own():
    for trial in range(3):
        test = protocol.layout_seed(TASK, trial)
        val = protocol.layout_seed(TASK, trial, split="val")
        demo = protocol.layout_seed(TASK, trial, demo=True)
        assert len({test, val, demo}) == 3
        assert val == protocol.stable_seed("val-layout", TASK, str(trial))      # the documented derivation
        assert protocol.policy_seed(TASK, trial, "lighting", split="val") == protocol.stable_seed(
            "val-policy", TASK, str(trial), "lighting")
    assert protocol.layout_seed(TASK, 0, split="test") == protocol.stable_seed("layout", TASK, "0")
    with pytest.raises(ValueError, match="unknown split 'train'; valid splits: test, val"):
        protocol.layout_seed(TASK, 0, split="train")
    with pytest.raises(ValueError, match="demo=True has its own seed stream"):
        protocol.policy_seed(TASK, 0, "nominal", demo=True, split="val")


def test_val_trials_have_other_layouts_and_are_reproducible():
    def digest(split):
        env = make(TASK, "nominal", 0, render=False, split=split)
        env.reset()
        return env.episode_summary()["layout_digest"]

    assert digest("val") == digest("val") != digest("test")
    with pytest.raises(ValueError, match="unknown split"):
        make(TASK, "nominal", 0, render=False, split="training")


@pytest.fixture(scope="module")
def val_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("val")
    cfg = EvalConfig(policy="noop", tasks=(TASK,), conditions=("nominal",), trials=1, out=str(out), split="val")
    return out, run_eval(cfg, show_progress=False)


def test_a_val_run_records_its_split_and_its_seeds(val_run):
    out, res = val_run
    assert res["protocol"]["split"] == "val" and "'val-'" in res["protocol"]["seeds"]
    rec = res["per_episode"][0]
    assert rec["seed"] == protocol.layout_seed(TASK, 0, split="val")
    assert rec["policy_seed"] == protocol.policy_seed(TASK, 0, "nominal", split="val")
    assert json.loads((out / "run.json").read_text())["split"] == "val"
    # The same directory cannot be resumed as a test run: the episodes are of other trials.
    with pytest.raises(ValueError, match="different run"):
        run_eval(EvalConfig(policy="noop", tasks=(TASK,), conditions=("nominal",), trials=1, out=str(out)),
                 show_progress=False)


def test_the_leaderboard_refuses_a_val_run_in_one_sentence(val_run):
    _, res = val_run
    with pytest.raises(SubmissionError) as err:
        validate_results(res, None, allow_partial=True)
    assert len(err.value.problems) == 1 and "'val' split" in err.value.problems[0]


def test_cli_split_flag(tmp_path, capsys):
    assert cli_main(["eval", "--policy", "noop", "--tasks", TASK, "--conditions", "nominal", "--trials", "1",
                     "--split", "val", "--out", str(tmp_path / "v"), "--quiet"]) == 0
    assert "'val' split" in capsys.readouterr().out
    assert json.loads((tmp_path / "v" / "results.json").read_text())["protocol"]["split"] == "val"
