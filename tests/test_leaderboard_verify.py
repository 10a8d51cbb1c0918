"""`leaderboard verify`: the stored action logs replay every episode exactly, and forgeries that pass
submit's consistency checks are caught episode by episode."""
from __future__ import annotations

import numpy as np
import pytest

import test_leaderboard_support as sup
from slim_envs.cli import main as cli_main
from slim_envs.leaderboard.board import build_board


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return sup.sample_run(tmp_path_factory.getbasetemp())


@pytest.fixture()
def db(tmp_path):
    return f"sqlite:///{tmp_path / 'board.sqlite'}"


def _cli(*args) -> int:
    return cli_main(["leaderboard", *map(str, args)])


def test_a_genuine_entry_replays_exactly_and_the_board_says_so(run_dir, db, capsys):
    assert _cli("submit", run_dir, "--db", db, "--allow-partial") == 0
    assert _cli("verify", "1", "--db", db, "--quiet") == 0
    out = capsys.readouterr().out
    assert "entry 1: replayed 2 episode(s); every one matches its record bit for bit" in out
    (row,) = build_board(sup.entries(db)).apart
    assert row.replay() == "verified"


def test_forgeries_that_pass_submit_are_caught_by_verify(run_dir, db, tmp_path, capsys):
    # Two episodes (trial 0 in both conditions), each forged in a way submit cannot see.
    results = sup.sub_grid(sup.load(run_dir), sup.CONDITIONS, 1)
    nominal, lighting = results["per_episode"]
    nominal["milestones"]["carrot_grasped"] -= 20          # still score 1, still before the end
    results = sup.recompute_aggregate(results)
    variant = sup.write_variant(run_dir, tmp_path / "forged", results)
    log = variant / lighting["actions_path"]
    actions = np.load(log)
    actions[:10, 2] = np.clip(actions[:10, 2] + 0.5, -1, 1)   # the arm moved otherwise than reported
    np.save(log, actions)

    assert _cli("submit", variant, "--db", db, "--allow-partial", "--name", "forged") == 0
    assert _cli("verify", "forged", "--db", db, "--quiet") == 1
    out = capsys.readouterr().out
    assert "entry 1: replayed 2 episode(s); verdict: diverged (2 episode(s) do NOT match" in out
    nominal_line = next(line for line in out.splitlines() if "carrot_in_bowl/nominal/0 [diverged]:" in line)
    assert "milestones recorded" in nominal_line and "final_state_digest" not in nominal_line
    lighting_line = next(line for line in out.splitlines() if "carrot_in_bowl/lighting/0 [diverged]:" in line)
    assert "final_state_digest recorded" in lighting_line
    assert "likely cause: none found" in out
    board = build_board(sup.entries(db))
    (row,) = board.failed   # out of every other list, with what verify found
    assert row.replay() == "FAILED" and board.apart == []
    assert "verify replayed 2 episode(s) and 2 did not match their records" in row.entry.verification_note


def test_an_entry_without_logs_cannot_be_verified(run_dir, db, tmp_path, capsys):
    results = sup.load(run_dir)
    for rec in results["per_episode"]:
        rec["actions_path"] = None
    variant = sup.write_variant(run_dir, tmp_path / "nologs", results)
    assert _cli("submit", variant, "--db", db, "--allow-partial") == 0
    assert _cli("verify", "1", "--db", db) == 2
    assert "has no action logs to replay" in capsys.readouterr().err


def test_same_outcome_with_other_bits_is_its_own_verdict_and_names_the_machine(run_dir, db, tmp_path, capsys):
    # As if another CPU had produced the entry: equal scores, milestones and steps, final positions a
    # hair apart, another final-state digest, and another machine fingerprint.
    results = sup.sub_grid(sup.load(run_dir), sup.CONDITIONS, 1)
    rec = results["per_episode"][0]
    rec["final_state_digest"] = "0" * 64
    rec["final_qpos"] = [x + 1e-5 for x in rec["final_qpos"]]
    results["protocol"]["machine"] = dict(results["protocol"]["machine"], cpu="Some Other CPU", blas_coretype="Prescott")
    variant = sup.write_variant(run_dir, tmp_path / "othercpu", results)
    assert _cli("submit", variant, "--db", db, "--allow-partial", "--name", "othercpu") == 0
    assert _cli("verify", "othercpu", "--db", db, "--quiet") == 0
    out = capsys.readouterr().out
    assert "verdict: same outcome (1 identical, 1 with equal scores" in out
    assert "final positions within 1e-05 of the record" in out
    assert "likely cause: only the machine differs" in out and "Prescott" in out


def test_states_beyond_the_tolerance_diverge_and_package_versions_are_named(run_dir, db, tmp_path, capsys):
    results = sup.sub_grid(sup.load(run_dir), sup.CONDITIONS, 1)
    rec = results["per_episode"][0]
    rec["final_state_digest"] = "0" * 64
    rec["final_qpos"] = [x + 0.01 for x in rec["final_qpos"]]
    results["protocol"]["versions"] = dict(results["protocol"]["versions"], numpy="1.0.0")
    variant = sup.write_variant(run_dir, tmp_path / "oldnumpy", results)
    assert _cli("submit", variant, "--db", db, "--allow-partial", "--name", "oldnumpy") == 0
    assert _cli("verify", "oldnumpy", "--db", db, "--quiet") == 1
    out = capsys.readouterr().out
    assert "verdict: diverged" in out and "final positions differ by up to 0.01" in out
    assert "likely cause: package versions differ: the entry ran on numpy 1.0.0" in out
