"""`leaderboard submit`: a real results file goes in; every kind of tampering is rejected with a message
naming what is wrong, and nothing is stored."""
from __future__ import annotations

import copy

import numpy as np
import pytest

import test_leaderboard_support as sup
from slim_envs.cli import main as cli_main
from slim_envs.leaderboard.grid import Grid
from slim_envs.leaderboard.validate import SubmissionError, validate_results


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return sup.sample_run(tmp_path_factory.getbasetemp())


@pytest.fixture()
def db(tmp_path):
    return f"sqlite:///{tmp_path / 'board.sqlite'}"


def _submit(path, db, *extra) -> int:
    return cli_main(["leaderboard", "submit", str(path), "--db", db, *extra])


def test_a_real_run_is_stored_per_episode_and_marked(run_dir, db, capsys):
    assert _submit(run_dir, db, "--allow-partial", "--name", "expert", "--model-size-m", "0",
                   "--latency-ms", "1.5") == 0
    assert "stored entry 1 'expert'" in capsys.readouterr().out
    (entry,) = sup.entries(db)
    assert entry.partial and not entry.ranked and entry.uses_privileged and entry.has_action_logs
    assert entry.grid == Grid((sup.TASK,), sup.CONDITIONS, sup.TRIALS)
    results = sup.load(run_dir)
    assert entry.scores == {(r["task"], r["condition"], r["trial"]): r["score"] for r in results["per_episode"]}
    assert entry.latency_ms == 1.5 and entry.model_size_m == 0.0
    assert any("partial grid" in d for d in entry.deviations)


def test_model_size_comes_from_the_policy_metadata_unless_given(run_dir, db, tmp_path):
    results = sup.load(run_dir)
    assert "parameters" not in results["policy"]          # the expert reports none: the column stays empty
    results["policy"]["parameters"] = 1_870_311
    variant = sup.write_variant(run_dir, tmp_path / "with_parameters", results)
    assert _submit(run_dir, db, "--allow-partial") == 0
    assert _submit(variant, db, "--allow-partial", "--name", "reported") == 0
    results["policy"]["parameters"] = 1_870_312            # new content, so not refused as a duplicate
    override = sup.write_variant(run_dir, tmp_path / "overridden", results)
    assert _submit(override, db, "--allow-partial", "--name", "given", "--model-size-m", "2.5") == 0
    sizes = {e.name: e.model_size_m for e in sup.entries(db)}
    assert sizes["reported"] == 1.87 and sizes["given"] == 2.5
    assert [v for k, v in sizes.items() if k not in ("reported", "given")] == [None]


def test_an_exact_duplicate_is_rejected(run_dir, db, capsys):
    assert _submit(run_dir, db, "--allow-partial") == 0
    assert _submit(run_dir, db, "--allow-partial", "--name", "again") == 2
    assert "identical submission is already on the board as entry 1" in capsys.readouterr().err
    assert len(sup.entries(db)) == 1


def test_episode_order_and_timings_do_not_matter(run_dir, db, tmp_path, capsys):
    results = sup.load(run_dir)
    results["per_episode"].reverse()
    for rec in results["per_episode"]:
        rec["wall_time_s"] += 1.0
    results["run"]["wall_time_s"] = 0.0
    variant = sup.write_variant(run_dir, tmp_path / "reordered", results)
    assert _submit(run_dir, db, "--allow-partial") == 0
    assert _submit(variant, db, "--allow-partial") == 2   # accepted as valid, refused as the same content
    assert "identical submission is already on the board as entry 1" in capsys.readouterr().err


def test_the_order_tasks_and_conditions_ran_in_does_not_matter(run_dir):
    results = sup.load(run_dir)
    results["protocol"]["conditions"].reverse()
    sub = validate_results(results, run_dir, required=Grid((sup.TASK,), sup.CONDITIONS, sup.TRIALS))
    assert not sub.partial and sub.grid.conditions == sup.CONDITIONS


def test_a_partial_grid_needs_the_flag(run_dir, db, capsys):
    assert _submit(run_dir, db) == 2
    err = capsys.readouterr().err
    assert "the grid is incomplete" in err and "missing tasks plate_stack" in err and "--allow-partial" in err
    assert sup.entries(db) == []


def test_an_explicit_small_required_grid_makes_a_complete_entry(run_dir):
    results = sup.load(run_dir)
    sub = validate_results(results, run_dir, required=Grid((sup.TASK,), sup.CONDITIONS, sup.TRIALS))
    assert not sub.partial and sub.uses_privileged and len(sub.action_logs) == len(results["per_episode"])


def _first(results, condition="nominal", trial=0):
    return next(r for r in results["per_episode"] if r["condition"] == condition and r["trial"] == trial)


def _set(path, value):
    def mutate(r):
        node = r
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return mutate


TAMPERED = {
    "one score changed": (lambda r: _first(r).update(score=0.5),
                          "episode carrot_in_bowl/nominal/0: score is 0.5 but the furthest milestone reached"),
    "an episode removed": (lambda r: r["per_episode"].remove(_first(r, "lighting")),
                           "1 episode(s) of the declared grid are missing: carrot_in_bowl/lighting/0"),
    "an aggregate edited": (_set(("aggregate", "by_condition", "lighting"), 12.5),
                            "aggregate.by_condition.lighting is 12.5 but per_episode gives 100.0"),
    "a seed changed": (lambda r: _first(r).update(seed=_first(r)["seed"] + 1),
                       ("episode carrot_in_bowl/nominal/0: seed is ", "but slim_envs.protocol.layout_seed gives")),
    "a perturbation seed changed": (lambda r: _first(r, "lighting").update(perturbation_seed=7),
                                    "perturbation_seed is 7 but slim_envs.protocol.perturbation_seed gives"),
    "an episode duplicated": (lambda r: r["per_episode"].append(copy.deepcopy(_first(r))),
                              "episode carrot_in_bowl/nominal/0 appears twice"),
    "a layout differing across conditions": (lambda r: _first(r, "lighting").update(layout_digest="0" * 64),
                                             "trial carrot_in_bowl/0: layout_digest differs across conditions"),
    "an unknown milestone": (lambda r: _first(r)["milestones"].update(flew_away=3),
                             "milestone 'flew_away' is not one of the task's"),
    "a milestone after the episode's end": (lambda r: _first(r)["milestones"].update(carrot_grasped=10_000),
                                            "milestone 'carrot_grasped' was reached at step 10000, outside"),
    "an older protocol version": (_set(("protocol", "version"), 1), "protocol version is 1; this leaderboard takes version 3 only"),
    "no privileged flag": (lambda r: r["policy"].pop("uses_privileged"), "policy.uses_privileged is missing"),
    "no asset hash": (lambda r: r["protocol"].pop("assets_sha256"), "protocol.assets_sha256 (the assets' hash) is missing"),
    "an episode outside the grid": (lambda r: _first(r).update(trial=7), "carrot_in_bowl/nominal/7 is outside"),
    "only some action logs": (lambda r: _first(r).update(actions_path=None),
                              "1 of 2 episodes carry an action log; either all or none must"),
    "an action log outside the results": (lambda r: _first(r).update(actions_path="../../etc/passwd"),
                                          "must stay inside the results directory"),
}


@pytest.mark.parametrize("what", list(TAMPERED))
def test_a_tampered_results_file_is_rejected_and_nothing_stored(run_dir, db, tmp_path, capsys, what):
    mutate, message = TAMPERED[what]
    results = sup.load(run_dir)
    mutate(results)
    variant = sup.write_variant(run_dir, tmp_path / "tampered", results)
    assert _submit(variant, db, "--allow-partial") == 2
    err = capsys.readouterr().err
    assert "submission rejected, nothing stored" in err
    for part in (message,) if isinstance(message, str) else message:
        assert part in err, err
    assert sup.entries(db) == []


def test_a_damaged_action_log_is_rejected(run_dir, tmp_path):
    variant = sup.write_variant(run_dir, tmp_path / "v", sup.load(run_dir))
    rec = _first(sup.load(run_dir))
    np.save(variant / rec["actions_path"], np.zeros((3, 7), np.float32))
    with pytest.raises(SubmissionError, match=r"has shape \(3, 7\), expected \(\d+, 7\)"):
        validate_results(sup.load(variant), variant, allow_partial=True)
    (variant / rec["actions_path"]).unlink()
    with pytest.raises(SubmissionError, match="its action log actions/carrot_in_bowl/nominal/000.npy is missing"):
        validate_results(sup.load(variant), variant, allow_partial=True)


def test_other_assets_are_accepted_but_shown_apart(run_dir):
    results = sup.load(run_dir)
    results["protocol"]["assets_sha256"] = "ab" * 32
    sub = validate_results(results, run_dir, required=Grid((sup.TASK,), sup.CONDITIONS, sup.TRIALS))
    assert not sub.partial and not sub.assets_match
    assert any(d.startswith("other assets (sha256 abababababab") for d in sub.deviations)
