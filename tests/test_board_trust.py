"""The board ranks only what it has checked, through the real `slim-envs leaderboard`: a complete entry
waits unranked until its episodes are replayed, one whose replay fails leaves the ranking with the reason,
`verify --workers` gives the verdicts of one worker, render never overwrites a user's files, the committed
references carry the replay that ranks them, and results.md's interval is the board's."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import test_leaderboard_support as sup
from slim_envs.evaluation.results import aggregate, markdown_table, sort_records
from slim_envs.leaderboard.references import SUBMISSIONS_DIR, VERIFICATION_NAME, reference_dirs
from slim_envs.leaderboard.validate import content_sha256, load_results
from tests.helpers.cli import REPO, run_cli


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return sup.sample_run(tmp_path_factory.getbasetemp())


def _db(tmp_path) -> str:
    return f"sqlite:///{tmp_path / 'board.sqlite'}"


def _show(db) -> dict:
    shown = run_cli("leaderboard", "show", "--db", db, "--format", "json")
    assert shown.returncode == 0, shown.stderr[-2000:]
    return json.loads(shown.stdout)


def _reference_copy(tmp_path, name: str):
    dst = tmp_path / name
    shutil.copytree(SUBMISSIONS_DIR / name, dst, ignore=shutil.ignore_patterns(VERIFICATION_NAME, "checkpoint"))
    return dst


def test_a_complete_entry_is_not_ranked_before_its_episodes_are_replayed(tmp_path):
    db = _db(tmp_path)
    folder = _reference_copy(tmp_path, "noop")
    results, _ = load_results(folder)
    # A verification record in a submitted folder is the submitter's word: it counts for nothing.
    (folder / VERIFICATION_NAME).write_text(json.dumps({"content_sha256": content_sha256(results), "ok": True,
                                                        "episodes_checked": 200, "mismatches": 0}))
    stored = run_cli("leaderboard", "submit", folder, "--db", db)
    assert stored.returncode == 0, stored.stderr[-2000:]
    assert "not ranked until `slim-envs leaderboard verify 1` replays them" in stored.stdout
    board = _show(db)
    assert board["ranked"] == []
    (waiting,) = board["not_yet_verified"]
    assert waiting["name"] == "noop" and waiting["replay"] == "not run" and waiting["rank"] is None
    text = run_cli("leaderboard", "show", "--db", db).stdout
    assert "Not yet verified" in text and "not yet verified: `slim-envs leaderboard verify 1`" in text
    assert "(none yet)" in text


def test_an_entry_whose_replay_fails_leaves_the_ranking_with_the_reason(run_dir, tmp_path):
    results = sup.load(run_dir)
    forged = sup.write_variant(run_dir, tmp_path / "forged", results)
    log = forged / results["per_episode"][0]["actions_path"]
    actions = np.load(log)
    actions[:20, :3] = np.clip(actions[:20, :3] + 0.7, -1, 1)   # not the actions that made these records
    np.save(log, actions)
    db = _db(tmp_path)
    done = run_cli("leaderboard", "submit", forged, "--db", db, "--allow-partial", "--verify", "--quiet")
    assert done.returncode == 1, done.stderr[-2000:]
    assert "verdict: diverged" in done.stdout
    board = _show(db)
    (failed,) = board["failed_verification"]
    assert failed["rank"] is None and failed["replay"] == "FAILED" and board["shown_apart"] == []
    assert "did not match their records (first: carrot_in_bowl/" in failed["verification_failure"]
    for fmt in ("table", "md"):
        text = run_cli("leaderboard", "show", "--db", db, "--format", fmt).stdout
        assert "Failed verification" in text and "verification failed: verify replayed 2 episode(s)" in text


def test_verify_with_workers_gives_the_verdicts_of_one_worker(run_dir, tmp_path):
    db = _db(tmp_path)
    assert run_cli("leaderboard", "submit", run_dir, "--db", db, "--allow-partial").returncode == 0
    one = run_cli("leaderboard", "verify", "1", "--db", db, "--quiet")
    two = run_cli("leaderboard", "verify", "1", "--db", db, "--quiet", "--workers", "2")
    assert one.returncode == two.returncode == 0, (one.stderr[-1000:], two.stderr[-1000:])
    assert one.stdout == two.stdout and "every one matches its record bit for bit" in one.stdout
    assert _show(db)["shown_apart"][0]["replay"] == "verified"
    bad = run_cli("leaderboard", "verify", "1", "--db", db, "--workers", "0")
    assert bad.returncode == 2 and "worker processes >= 1" in bad.stderr


def test_render_never_overwrites_a_users_files(run_dir, tmp_path):
    db = _db(tmp_path)
    assert run_cli("leaderboard", "submit", run_dir, "--db", db, "--allow-partial").returncode == 0
    mine = tmp_path / "site"
    mine.mkdir()
    (mine / "index.html").write_text("<html>my own page</html>\n")
    refused = run_cli("leaderboard", "render", "--db", db, "--out", mine)
    assert refused.returncode == 2 and "index.html that `leaderboard render` did not write" in refused.stderr
    assert (mine / "index.html").read_text() == "<html>my own page</html>\n"
    fresh = tmp_path / "board"
    victim = tmp_path / "notes.md"
    victim.write_text("my notes\n")
    for attempt in range(2):   # a new folder, then the board it wrote (with a symlink planted in it)
        done = run_cli("leaderboard", "render", "--db", db, "--out", fresh)
        assert done.returncode == 0, done.stderr[-2000:]
        if attempt == 0:
            (fresh / "leaderboard.md").unlink()
            (fresh / "leaderboard.md").symlink_to(victim)
    assert "slim-envs leaderboard render" in (fresh / "index.html").read_text()
    assert victim.read_text() == "my notes\n" and not (fresh / "leaderboard.md").is_symlink()


def test_the_committed_references_carry_the_replay_that_ranks_them(tmp_path):
    """Each reference folder's verification.json is the replay of exactly its results (the content hash),
    a board seeded from them ranks those references and lists the others as not yet verified, and the
    committed board shows the same."""
    from slim_envs.leaderboard.board import build_board
    from slim_envs.leaderboard.connect import database
    from slim_envs.leaderboard.references import record_reference_verifications, seed_references
    from slim_envs.leaderboard.storage import list_entries
    replayed = set()
    for folder in reference_dirs():
        if not (folder / VERIFICATION_NAME).is_file():
            continue
        outcome = json.loads((folder / VERIFICATION_NAME).read_text())
        results, _ = load_results(folder)
        assert outcome["content_sha256"] == content_sha256(results), folder.name
        assert outcome["ok"] and outcome["mismatches"] == 0, folder.name
        assert outcome["episodes_checked"] == len(results["per_episode"]), folder.name
        replayed.add(folder.name)
    assert "expert" in replayed
    with database(_db(tmp_path)) as engine:   # what the default board does when a fresh clone opens it
        seed_references(engine)
        assert record_reference_verifications(engine) == len(replayed)
        assert record_reference_verifications(engine) == 0   # once
        board = build_board(list_entries(engine))
    v1 = {d.name for d in reference_dirs() if d.name != "expert-extended"}
    assert {r.entry.name for r in board.ranked} == v1 & replayed
    assert {r.entry.name for r in board.unverified} == v1 - replayed and board.failed == []
    committed = (REPO / "leaderboard" / "leaderboard.md").read_text().split("### ")[1]
    rows = [line for line in committed.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert {line.split(" | ")[2] for line in rows} == v1 & replayed
    assert all(line.rstrip(" |").endswith("verified") for line in rows)


def test_results_md_and_the_board_give_one_interval(tmp_path):
    db = _db(tmp_path)
    folder = _reference_copy(tmp_path, "slim-cpu")
    assert run_cli("leaderboard", "submit", folder, "--db", db).returncode == 0
    (row,) = _show(db)["not_yet_verified"]
    records = sort_records(json.loads((folder / "results.json").read_text())["per_episode"])
    agg = aggregate(records)   # what eval writes into results.json and results.md
    assert agg["ci_method"] == "paired trial bootstrap"
    assert agg["overall_ci95"] == row["overall_ci95"] and agg["by_condition_ci95"] == row["by_condition_ci95"]
    lo, hi = row["overall_ci95"]
    assert f"(95% paired bootstrap CI {lo:.1f}-{hi:.1f})" in markdown_table(agg)


@pytest.mark.slow
def test_noops_real_logs_with_raised_scores_are_caught_and_unranked(tmp_path):
    """The issue's attack: noop's real action logs, every carrot_in_bowl score raised to 1 with its
    milestones, the aggregate recomputed: submit accepts it (it is consistent), the replay does not."""
    folder = _reference_copy(tmp_path, "noop")
    results = json.loads((folder / "results.json").read_text())
    for rec in results["per_episode"]:
        if rec["task"] == "carrot_in_bowl":
            rec.update(score=1.0, milestones={"carrot_grasped": 10, "carrot_in_bowl": 20}, steps=21)
    results = sup.recompute_aggregate(results)
    (folder / "results.json").write_text(json.dumps(results))
    for rec in results["per_episode"]:   # logs as long as the claimed episodes
        if rec["task"] == "carrot_in_bowl":
            np.save(folder / rec["actions_path"], np.load(folder / rec["actions_path"])[:21])
    db = _db(tmp_path)
    done = run_cli("leaderboard", "submit", folder, "--db", db, "--verify", "--workers", "2", "--quiet",
                   timeout=3600)
    assert done.returncode == 1, done.stderr[-2000:]
    board = _show(db)
    assert board["ranked"] == [] and [r["name"] for r in board["failed_verification"]] == ["noop"]


def test_an_action_log_symlinked_out_of_the_results_folder_is_refused(run_dir, tmp_path):
    results = sup.load(run_dir)
    variant = sup.write_variant(run_dir, tmp_path / "linked", results)
    elsewhere = tmp_path / "elsewhere.npy"
    log = variant / results["per_episode"][0]["actions_path"]
    shutil.move(log, elsewhere)
    log.symlink_to(elsewhere)
    done = run_cli("leaderboard", "submit", variant, "--allow-partial", "--db", _db(tmp_path))
    assert done.returncode == 2 and "leads out of the results directory (a symlink)" in done.stderr


def test_a_results_file_that_was_given_privileged_facts_is_marked_whatever_it_declares(run_dir, tmp_path):
    results = sup.load(run_dir)
    results["policy"].update(uses_privileged=False, privileged_given=True)
    variant = sup.write_variant(run_dir, tmp_path / "given", results)
    done = run_cli("leaderboard", "submit", variant, "--allow-partial", "--db", _db(tmp_path))
    assert done.returncode == 0, done.stderr[-2000:]
    assert "(privileged observations)" in done.stdout
    assert _show(_db(tmp_path))["shown_apart"][0]["uses_privileged"] is True


def test_verify_references_names_the_folders_it_knows_when_given_another():
    refused = run_cli("leaderboard", "verify", "--references", "not-a-reference")
    assert refused.returncode == 2
    assert "no reference folder named not-a-reference; the references are" in refused.stderr
    assert "noop" in refused.stderr
