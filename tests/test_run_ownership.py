"""A run owns its folder and a policy sees what it declared, through the real `slim-envs eval`:
folders that are not runs are refused, nothing a policy does to OUT changes the run's records, its
children die with it, it cannot move the run by changing directory, and it is given `privileged` (and
recorded as given it) only when it declares it uses it."""
from __future__ import annotations

import json
import os
import shutil
import time

import numpy as np

from tests.helpers.cli import REPO, episodes, eval_cli, popen_cli, run_cli

ATTACK = "tests.helpers.adversarial_policies:"


def _results(out) -> dict:
    return json.loads((out / "results.json").read_text())


def test_a_folder_holding_another_programs_episodes_is_refused_and_left_alone(tmp_path):
    donor = tmp_path / "donor"
    done = eval_cli("noop", donor)
    assert done.returncode == 0, done.stderr[-2000:]
    target = tmp_path / "not-a-run"
    target.mkdir()
    forged = [dict(r, score=1.0) for r in episodes(donor)]
    (target / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in forged))
    before = (target / "episodes.jsonl").read_bytes()
    refused = eval_cli("noop", target)
    assert refused.returncode == 2
    assert "is not an eval run folder (it has no run.json) and is not empty (episodes.jsonl)" in refused.stderr
    assert (target / "episodes.jsonl").read_bytes() == before and not (target / "results.json").exists()


def test_a_fresh_run_reports_nothing_restored(tmp_path):
    done = eval_cli("noop", tmp_path / "fresh")
    assert done.returncode == 0, done.stderr[-2000:]
    assert "restored from the run's own records" not in done.stderr
    assert "restored" not in _results(tmp_path / "fresh")["run"]


def test_a_users_own_files_are_never_overwritten_by_eval(tmp_path):
    mine = tmp_path / "my-notes"
    mine.mkdir()
    for name in ("results.md", "progress.png"):
        (mine / name).write_text(f"my own {name}\n")
    refused = eval_cli("noop", mine)
    assert refused.returncode == 2 and "not an eval run folder" in refused.stderr
    assert (mine / "results.md").read_text() == "my own results.md\n"
    assert (mine / "progress.png").read_text() == "my own progress.png\n"


def test_a_policy_deleting_and_editing_the_runs_files_changes_nothing(tmp_path):
    out = tmp_path / "run"
    victim = tmp_path / "my-diary.txt"
    victim.write_text("dear diary\n")
    os.environ.update(SLIM_ATTACK_OUT=str(out), SLIM_ATTACK_VICTIM=str(victim))
    try:
        done = eval_cli(ATTACK + "vandal", out, "--record-actions", trials=2)
    finally:
        del os.environ["SLIM_ATTACK_OUT"], os.environ["SLIM_ATTACK_VICTIM"]
    assert done.returncode == 0, done.stderr[-2000:]
    assert victim.read_text() == "dear diary\n" and not (out / "episodes.jsonl").is_symlink()
    assert "restored from the run's own records" in done.stderr
    results = _results(out)
    recs = episodes(out)
    assert sorted(r["trial"] for r in recs) == [0, 1] and all("layout_digest" in r for r in recs)
    assert json.loads((out / "run.json").read_text())["policy"] == ATTACK + "vandal"
    assert (out / ".lock").is_file()
    assert {"run.json", "episodes.jsonl"} <= {w.split(" ")[0] for w in results["run"]["restored"]}
    for rec in results["per_episode"]:   # the action logs are the executed actions again, not the vandal's
        assert np.load(out / rec["actions_path"]).shape == (rec["steps"], 7)
    again = eval_cli("noop", out)   # a resume is refused as another run's (its identity survived)
    assert again.returncode == 2 and "holds episodes of a different run" in again.stderr


def test_a_child_the_policy_forked_does_not_outlive_the_run(tmp_path):
    pidfile = tmp_path / "children"
    os.environ["SLIM_ATTACK_PIDFILE"] = str(pidfile)
    try:
        done = eval_cli(ATTACK + "forker", tmp_path / "run")
    finally:
        del os.environ["SLIM_ATTACK_PIDFILE"]
    assert done.returncode == 0, done.stderr[-2000:]
    pids = [int(p) for p in pidfile.read_text().split()]
    assert pids
    deadline = time.monotonic() + 10
    alive = pids
    while alive and time.monotonic() < deadline:   # SIGKILL is delivered asynchronously
        alive = [p for p in pids if _alive(p)]
        time.sleep(0.2)
    assert not alive, f"children {alive} of the policy survived the run"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"   # a zombie is gone, only unreaped
    except FileNotFoundError:
        return False


def test_an_in_process_policy_changing_directory_does_not_move_the_run(tmp_path):
    rel = tmp_path.relative_to(REPO) if tmp_path.is_relative_to(REPO) else None
    out = "runs-test-wanderer" if rel is None else str(rel / "run")
    try:
        done = eval_cli(ATTACK + "wanderer", out, "--in-process")
        assert done.returncode == 0, done.stderr[-2000:]
        assert (REPO / out / "results.json").is_file() and len(episodes(REPO / out)) == 1
    finally:
        shutil.rmtree(REPO / out, ignore_errors=True)


def test_privileged_observations_reach_only_a_policy_that_declares_them(tmp_path):
    hidden = tmp_path / "secret"
    done = eval_cli(ATTACK + "secret_expert", hidden)
    assert done.returncode == 0, done.stderr[-2000:]
    (rec,) = _results(hidden)["per_episode"]
    assert rec["score"] == 0.0 and "privileged" in rec["error"]   # the expert found no object poses
    policy = _results(hidden)["policy"]
    assert policy["uses_privileged"] is False and policy["privileged_given"] is False
    declared = tmp_path / "expert"
    done = eval_cli("expert", declared)
    assert done.returncode == 0, done.stderr[-2000:]
    assert _results(declared)["per_episode"][0]["score"] == 1.0
    assert _results(declared)["policy"]["privileged_given"] is True


def test_metadata_cannot_overwrite_the_runners_fields(tmp_path):
    out = tmp_path / "claims"
    done = eval_cli(ATTACK + "claims_runner_fields", out)
    assert done.returncode == 0, done.stderr[-2000:]
    policy = _results(out)["policy"]
    assert policy["spec"] == ATTACK + "claims_runner_fields"
    assert policy["uses_privileged"] is False and policy["privileged_given"] is False
    assert policy["metadata_overridden"] == {"spec": "expert", "uses_privileged": True, "privileged_given": True}
    submitted = run_cli("leaderboard", "submit", out, "--allow-partial", "--db", f"sqlite:///{tmp_path / 'b.sqlite'}")
    assert submitted.returncode == 0 and "privileged" not in submitted.stdout


def test_a_factory_that_sleeps_is_bounded_by_the_policy_timeout(tmp_path):
    start = time.monotonic()
    done = eval_cli(ATTACK + "sleepy", tmp_path / "run", "--policy-timeout", "3")
    took = time.monotonic() - start
    assert done.returncode == 2
    assert "building the policy took longer than the --policy-timeout of 3 s" in done.stderr
    assert took < 60   # the factory sleeps 60 s: it was stopped, not waited for
    assert not (tmp_path / "run" / "run.json").exists()


def test_huge_finite_actions_are_clipped_not_refused(tmp_path):
    out = tmp_path / "huge"
    done = eval_cli(ATTACK + "huge_actions", out, "--record-actions")
    assert done.returncode == 0, done.stderr[-2000:]
    (rec,) = _results(out)["per_episode"]
    assert rec["error"] is None
    logged = np.load(out / rec["actions_path"])
    assert logged.dtype == np.float32 and np.all(np.abs(logged) == 1.0)


def test_concurrent_exports_to_one_folder_are_refused(tmp_path):
    demos = _demo_dir(tmp_path)
    out = tmp_path / "export"
    first = popen_cli("demos", "export", demos, "--format", "lerobot", "--out", out)
    time.sleep(0.5)
    deadline = time.monotonic() + 60
    second = None
    while time.monotonic() < deadline and first.poll() is None:
        second = run_cli("demos", "export", demos, "--format", "lerobot", "--out", out)
        if "being written by another" in second.stderr:
            break
        time.sleep(0.2)
    first.communicate(timeout=300)
    assert first.returncode == 0
    assert second is not None and second.returncode == 2, second and second.stderr
    assert "is being written by another `demos export`" in second.stderr
    assert (out / "videos").is_dir() and not (tmp_path / "export.lock").exists()


def _demo_dir(tmp_path):
    """Two generated demos of one task (the demo tests' own generator command)."""
    demos = tmp_path / "demos"
    made = run_cli("demos", "--tasks", "carrot_in_bowl", "--per-task", "1", "--out", demos, "--quiet", timeout=600)
    assert made.returncode == 0, made.stderr[-2000:]
    return demos
