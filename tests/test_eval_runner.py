"""The evaluation runner: results format, resume after interruption, bad policies, worker independence."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from slim_envs.cli import main as cli_main
from slim_envs.evaluation.runner import EvalConfig, run_eval

EPISODE_KEYS = {"task", "condition", "trial", "seed", "score", "milestones", "steps", "wall_time_s", "policy_time_s",
                "sim_time_s", "error", "layout_digest", "final_state_digest", "actions_path"}


def _cfg(out, policy="noop", trials=2, **kw):
    return EvalConfig(policy=policy, tasks=("carrot_in_bowl",), conditions=("nominal",), trials=trials, out=str(out),
                      **kw)


def _stable(rec: dict) -> dict:
    """An episode record without its timings (which vary run to run)."""
    return {k: v for k, v in rec.items() if not k.endswith("time_s")}


@pytest.fixture(scope="module")
def noop_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("noop")
    return out, run_eval(_cfg(out), show_progress=False)


def test_results_file_has_the_documented_shape(noop_run):
    out, res = noop_run
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["aggregate"] == res["aggregate"]
    proto = on_disk["protocol"]
    for key in ("version", "tasks", "conditions", "trials", "seeds", "assets_sha256", "versions", "package"):
        assert key in proto, key
    assert proto["versions"]["mujoco"] == "4.0.1"
    assert len(on_disk["per_episode"]) == 2
    for rec in on_disk["per_episode"]:
        assert EPISODE_KEYS <= set(rec), EPISODE_KEYS - set(rec)
        assert rec["score"] == 0.0 and rec["steps"] == 300 and rec["error"] is None
        assert len(rec["layout_digest"]) == 64 and len(rec["final_state_digest"]) == 64
    agg = on_disk["aggregate"]
    assert agg["grid"] == {"carrot_in_bowl": {"nominal": 0.0}} and agg["overall"] == 0.0
    assert on_disk["policy"]["uses_privileged"] is False
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 2
    assert "| carrot_in_bowl |" in (out / "results.md").read_text()


def test_resume_skips_finished_episodes_and_drops_a_torn_line(noop_run, tmp_path):
    out, res = noop_run
    # An interrupted run: the first episode finished, the second was being written when killed.
    lines = (out / "episodes.jsonl").read_text().splitlines()
    (tmp_path / "episodes.jsonl").write_text(lines[0] + "\n" + lines[1][: len(lines[1]) // 2])
    (tmp_path / "run.json").write_text((out / "run.json").read_text())
    resumed = run_eval(_cfg(tmp_path), show_progress=False)
    assert resumed["run"]["episodes_run_now"] == 1
    assert [_stable(r) for r in resumed["per_episode"]] == [_stable(r) for r in res["per_episode"]]
    assert resumed["aggregate"] == res["aggregate"]
    # Running again does nothing new.
    assert run_eval(_cfg(tmp_path), show_progress=False)["run"]["episodes_run_now"] == 0


def test_a_different_run_in_the_same_directory_is_refused(noop_run):
    out, _ = noop_run
    with pytest.raises(ValueError, match="different run"):
        run_eval(_cfg(out, policy="random"), show_progress=False)


@pytest.mark.parametrize("factory, words", [
    ("raises", "always fails"), ("returns_nan", "non-finite"), ("wrong_shape", "shape"),
    ("hangs", "timeout"), ("fails_on_second_call", "second call"),
])
def test_bad_policies_score_zero_with_the_error_recorded(tmp_path, factory, words):
    cfg = _cfg(tmp_path, policy=f"tests.helpers.bad_policies:{factory}", trials=2, policy_timeout_s=1.0)
    res = run_eval(cfg, show_progress=False)
    assert len(res["per_episode"]) == 2
    for rec in res["per_episode"]:
        assert rec["score"] == 0.0 and rec["error"] and words in rec["error"], rec["error"]
    assert res["aggregate"]["errored_episodes"] == 2


def test_cli_eval_exits_zero_and_reports_errors(tmp_path, capsys):
    code = cli_main(["eval", "--policy", "tests.helpers.bad_policies:raises", "--tasks", "carrot_in_bowl",
                     "--conditions", "nominal", "--trials", "1", "--out", str(tmp_path), "--quiet"])
    assert code == 0
    assert "1 episode(s) errored" in capsys.readouterr().out


def test_cli_rejects_unknown_names(tmp_path, capsys):
    assert cli_main(["eval", "--tasks", "carrot_in_box", "--out", str(tmp_path)]) == 2
    assert "valid tasks" in capsys.readouterr().err


def test_two_workers_give_the_same_episodes_as_one(noop_run, tmp_path):
    _, res = noop_run
    two = run_eval(_cfg(tmp_path, workers=2), show_progress=False)
    assert [_stable(r) for r in two["per_episode"]] == [_stable(r) for r in res["per_episode"]]


def test_a_killed_run_resumes_to_the_same_results(noop_run, tmp_path):
    """SIGKILL a real `slim-envs eval` after its first episode lands, re-run it, compare with a clean run."""
    import os
    import signal
    import subprocess
    import sys
    import time
    _, clean = noop_run
    repo = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, "-m", "slim_envs.cli", "eval", "--policy", "noop", "--tasks", "carrot_in_bowl",
           "--conditions", "nominal", "--trials", "2", "--out", str(tmp_path), "--quiet"]
    proc = subprocess.Popen(cmd, cwd=repo, env=dict(os.environ, PYTHONPATH=str(repo)),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = tmp_path / "episodes.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and not (log.exists() and log.read_text().count("\n") >= 1):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    assert log.read_text().count("\n") == 1, "the run should have been killed between its two episodes"
    assert not (tmp_path / "results.json").exists()
    resumed = run_eval(_cfg(tmp_path), show_progress=False)
    assert resumed["run"]["episodes_run_now"] == 1
    assert [_stable(r) for r in resumed["per_episode"]] == [_stable(r) for r in clean["per_episode"]]
    assert resumed["aggregate"] == clean["aggregate"]
