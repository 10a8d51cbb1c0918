"""`slim-envs leaderboard rescore` through the real command line, on a small real entry: three episodes of
the slim-cpu-kp-swa entry as it was recorded under protocol 2 (its results and action logs kept in
tests/fixtures/rescore-v2-swa, since the committed entry has been re-run under protocol 3), replayed under
the current detectors, stored beside nothing, verified, and shown with their failure labels."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from slim_envs import protocol
from tests.helpers.cli import REPO, run_cli

SOURCE = REPO / "tests" / "fixtures" / "rescore-v2-swa"
TASK, CONDITION, TRIALS = "wipe_board", "nominal", 3


def v2_results() -> dict:
    """The entry's protocol-2 results (its wipe_board/nominal trials 0-2)."""
    return json.loads((SOURCE / "results.json").read_text())


def make_entry(folder: Path, trials: int) -> Path:
    """A results folder of the first ``trials`` wipe_board/nominal episodes, with their logs, as recorded."""
    results = v2_results()
    assert results["protocol"]["version"] == 2
    records = [r for r in results["per_episode"]
               if r["task"] == TASK and r["condition"] == CONDITION and r["trial"] < trials]
    for rec in records:
        dst = folder / rec["actions_path"]
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(SOURCE / rec["actions_path"], dst)
    results["per_episode"] = records
    results["protocol"].update(tasks=[TASK], conditions=[CONDITION], trials=trials)
    (folder / "results.json").write_text(json.dumps(results))
    return folder


@pytest.fixture(scope="module")
def small_entry(tmp_path_factory) -> Path:
    return make_entry(tmp_path_factory.mktemp("entry") / "swa-wipe", TRIALS)


def test_rescore_replays_stores_and_verifies_a_small_entry(small_entry, tmp_path):
    db = f"sqlite:///{tmp_path / 'board.sqlite'}"
    out = tmp_path / "rescored"
    refused = run_cli("leaderboard", "submit", small_entry, "--allow-partial", "--db", db)
    assert refused.returncode != 0 and f"takes version {protocol.PROTOCOL_VERSION} only" in refused.stderr
    done = run_cli("leaderboard", "rescore", small_entry, "--out", out, "--allow-partial", "--quiet", "--db", db)
    assert done.returncode == 0, done.stderr
    assert f"re-scored {TRIALS} episodes" in done.stdout and "stored entry 1 'swa-wipe-v3'" in done.stdout
    results = json.loads((out / "results.json").read_text())
    assert results["protocol"]["version"] == protocol.PROTOCOL_VERSION
    assert results["rescore"]["from"] == "swa-wipe" and results["rescore"]["from_protocol_version"] == 2
    old = {r["trial"]: r for r in json.loads((small_entry / "results.json").read_text())["per_episode"]}
    note = (out / "RESCORE.md").read_text()
    for rec in results["per_episode"]:
        was = old[rec["trial"]]
        assert rec["rescored"]["old_score"] == was["score"] and rec["failure"]
        # The physics does not depend on the detectors: the same steps end in the same state.
        if rec["steps"] == was["steps"]:
            assert rec["final_state_digest"] == was["final_state_digest"]
        assert f"| {TASK}/{CONDITION}/{rec['trial']} | {float(was['score']):g} | {float(rec['score']):g} |" in note
    verified = run_cli("leaderboard", "verify", "swa-wipe-v3", "--quiet", "--db", db)
    assert verified.returncode == 0 and "bit for bit" in verified.stdout, verified.stdout + verified.stderr
    shown = run_cli("leaderboard", "show", "--metrics", "--condition", CONDITION, "--db", db)
    assert shown.returncode == 0 and "failure labels:" in shown.stdout and TASK in shown.stdout
    again = run_cli("leaderboard", "rescore", small_entry, "--out", out, "--no-submit", "--db", db)
    assert again.returncode != 0 and "exists already" in again.stderr and "Traceback" not in again.stderr


def test_rescore_in_place_keeps_the_old_results_beside(tmp_path):
    folder = make_entry(tmp_path / "one", 1)
    done = run_cli("leaderboard", "rescore", folder, "--in-place", "--no-submit", "--quiet")
    assert done.returncode == 0, done.stderr
    assert json.loads((folder / "results.protocol-v2.json").read_text())["protocol"]["version"] == 2
    assert json.loads((folder / "results.json").read_text())["protocol"]["version"] == protocol.PROTOCOL_VERSION
    twice = run_cli("leaderboard", "rescore", folder, "--in-place", "--no-submit", "--quiet")
    assert twice.returncode != 0 and "already protocol" in twice.stderr and "Traceback" not in twice.stderr


def test_rescore_of_a_folder_without_results_is_one_sentence(tmp_path):
    res = run_cli("leaderboard", "rescore", tmp_path, "--no-submit")
    assert res.returncode != 0 and "no results file" in res.stderr and "Traceback" not in res.stderr
