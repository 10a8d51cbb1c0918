"""A policy cannot take the run down: each way of dying costs its episode, through the real CLI."""
from __future__ import annotations

import json

import pytest

from tests.helpers.cli import episodes, eval_cli

DYING = "tests.helpers.dying_policies"
QUICK = "tests.helpers.bad_policies:raises"   # fails at its first act: a run of one reset per episode


def _results(out):
    return json.loads((out / "results.json").read_text())


# Each way of dying with one and two workers would be 8 runs of ~10 s; these 5 cover each way and each
# worker count (the two deaths that used to break the process pool with both).
@pytest.mark.parametrize("factory, cause, workers", [
    ("exits", "exited with code 3", 1),
    ("exits", "exited with code 3", 2),
    ("segfaults", "killed by signal SIGSEGV", 2),
    ("system_exit", "SystemExit: 7", 1),
    ("keyboard_interrupt", "KeyboardInterrupt", 2),
])
def test_a_policy_that_ends_its_process_costs_only_its_episodes(tmp_path, workers, factory, cause):
    run = eval_cli(f"{DYING}:{factory}", tmp_path, "--workers", workers, trials=2)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "2 episode(s) errored" in run.stdout
    recs = episodes(tmp_path)
    assert sorted(r["trial"] for r in recs) == [0, 1]   # each episode once: nothing lost, nothing twice
    for rec in recs:
        assert rec["score"] == 0.0 and cause in rec["error"], rec["error"]
    assert _results(tmp_path)["aggregate"]["errored_episodes"] == 2
    # The same command again finds the grid finished; it does not die at the same episode for ever.
    again = eval_cli(f"{DYING}:{factory}", tmp_path, "--workers", workers, trials=2)
    assert again.returncode == 0 and _results(tmp_path)["run"]["episodes_run_now"] == 0
    assert len(episodes(tmp_path)) == 2


@pytest.mark.parametrize("workers", [1, 2])
def test_the_good_episode_beside_a_dying_one_is_kept(tmp_path, workers):
    run = eval_cli(f"{DYING}:exits_on_trial_one", tmp_path, "--workers", workers, trials=2)
    assert run.returncode == 0, run.stderr[-3000:]
    by_trial = {r["trial"]: r for r in episodes(tmp_path)}
    assert set(by_trial) == {0, 1} and len(episodes(tmp_path)) == 2
    assert by_trial[0]["error"] is None and by_trial[0]["steps"] == 300
    assert "exited with code 3" in by_trial[1]["error"]
    assert "1 episode(s) errored" in run.stdout


def test_retry_errors_reruns_only_the_errored_episodes_once(tmp_path):
    first = eval_cli(f"{DYING}:exits_on_trial_one", tmp_path, trials=2)
    assert first.returncode == 0, first.stderr[-3000:]
    good = next(r for r in episodes(tmp_path) if r["trial"] == 0)
    retried = eval_cli(f"{DYING}:exits_on_trial_one", tmp_path, "--retry-errors", trials=2)
    assert retried.returncode == 0, retried.stderr[-3000:]
    assert _results(tmp_path)["run"]["episodes_run_now"] == 1
    recs = episodes(tmp_path)
    assert sorted(r["trial"] for r in recs) == [0, 1]      # the old errored record is replaced, not kept
    assert next(r for r in recs if r["trial"] == 0) == good


def test_a_policy_with_only_reset_and_act_runs(tmp_path):
    # In-process: there the runner itself closes the policy (isolated, every _Dies policy above has no close).
    run = eval_cli(f"{DYING}:minimal_noop", tmp_path, "--in-process")
    assert run.returncode == 0, run.stderr[-3000:]
    (rec,) = episodes(tmp_path)
    assert rec["error"] is None and rec["steps"] == 300
    assert _results(tmp_path)["policy"]["name"] == "MinimalNoop"


@pytest.mark.parametrize("factory, words", [("object_metadata", "metadata['model'] is a object"),
                                             ("nan_metadata", "metadata['loss'] is nan")])
@pytest.mark.parametrize("isolation", [[], ["--in-process"]])
def test_metadata_results_cannot_hold_stops_the_run_before_any_episode(tmp_path, factory, words, isolation):
    run = eval_cli(f"{DYING}:{factory}", tmp_path, *isolation)
    assert run.returncode == 2
    err = run.stderr.strip()
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err, err
    assert not (tmp_path / "run.json").exists() and not (tmp_path / "results.json").exists()
    assert episodes(tmp_path) == []


@pytest.mark.parametrize("factory, words", [("complex_actions", "complex"), ("text_actions", "text")])
def test_actions_that_are_not_real_numbers_error_the_episode(tmp_path, factory, words):
    run = eval_cli(f"{DYING}:{factory}", tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    (rec,) = episodes(tmp_path)
    assert rec["score"] == 0.0 and words in rec["error"] and rec["steps"] == 0, rec["error"]


def test_a_mistyped_policy_leaves_the_directory_free_for_the_corrected_command(tmp_path):
    typo = eval_cli("nop", tmp_path)
    assert typo.returncode == 2 and "unknown policy spec 'nop'" in typo.stderr
    assert not (tmp_path / "run.json").exists()
    fixed = eval_cli(QUICK, tmp_path)
    assert fixed.returncode == 0, fixed.stderr[-3000:]
    assert len(episodes(tmp_path)) == 1


def test_a_second_run_on_the_same_out_is_refused_naming_the_first(tmp_path):
    import os

    from slim_envs.evaluation.run_lock import hold_run_directory
    with hold_run_directory(tmp_path):   # this test process plays the first run
        second = eval_cli(QUICK, tmp_path)
    assert second.returncode == 2
    assert f"in use by another eval run (pid {os.getpid()})" in second.stderr
    assert len(second.stderr.strip().splitlines()) == 1
    assert episodes(tmp_path) == [] and not (tmp_path / "run.json").exists()
    after = eval_cli(QUICK, tmp_path)   # the lock went with its holder
    assert after.returncode == 0, after.stderr[-3000:]


def test_two_runs_started_together_write_each_episode_once(tmp_path):
    from tests.helpers.cli import CELL, popen_cli
    procs = [popen_cli("eval", "--policy", QUICK, *CELL, "--trials", 2, "--out", tmp_path,
                       "--quiet") for _ in range(2)]
    outcomes = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(code for code, _ in outcomes)
    assert codes in ([0, 0], [0, 2]), outcomes   # the second waits its turn out or is refused; never both at once
    if codes == [0, 2]:
        assert "in use by another eval run" in next(err for code, err in outcomes if code == 2)
    assert sorted(r["trial"] for r in episodes(tmp_path)) == [0, 1]
