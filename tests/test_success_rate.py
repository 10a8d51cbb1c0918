"""The success rate (share of trials with score 1) beside progress: its Wilson interval, the results
aggregate and table, the board's show/render, and old results that lack it (derived from per_episode)."""
from __future__ import annotations

import copy
import json
import math

import pytest
from scipy.stats import binomtest

import test_leaderboard_support as sup
from slim_envs import protocol
from slim_envs.evaluation.results import aggregate, markdown_table, success_block, wilson_ci
from slim_envs.leaderboard.board import build_board
from slim_envs.leaderboard.references import SUBMISSIONS_DIR
from slim_envs.leaderboard.render import html_page
from slim_envs.leaderboard.tables import format_json, format_markdown, format_text, md_escape
from slim_envs.leaderboard.validate import SubmissionError, content_sha256, load_results, validate_results


@pytest.mark.parametrize("k, n", [(0, 10), (10, 10), (5, 10), (1, 50), (37, 200), (200, 200)])
def test_wilson_interval_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
    lo, hi = wilson_ci(k, n)
    assert lo == pytest.approx(100 * ci.low, abs=2e-3) and hi == pytest.approx(100 * ci.high, abs=2e-3)
    assert 0.0 <= lo <= 100 * k / n <= hi <= 100.0


def test_wilson_interval_of_nothing_is_nan():
    assert all(math.isnan(x) for x in wilson_ci(0, 0))


def _records(score_fn, tasks=protocol.TASKS, conditions=protocol.CONDITIONS, trials=10) -> list[dict]:
    return [{"task": t, "condition": c, "trial": i, "score": score_fn(t, c, i)}
            for t in tasks for c in conditions for i in range(trials)]


def test_aggregate_counts_only_full_scores_as_successes():
    # carrot_in_bowl: trials 0-3 complete, 4-6 reach the half milestone, the rest nothing; others fail.
    score = lambda t, c, i: (1.0 if i < 4 else 0.5 if i < 7 else 0.0) if t == "carrot_in_bowl" else 0.0
    agg = aggregate(_records(score))
    s = agg["success_rate"]
    assert s["grid"]["carrot_in_bowl"] == {c: 40.0 for c in protocol.CONDITIONS}
    assert s["by_task"]["carrot_in_bowl"] == 40.0 and s["by_task"]["plate_stack"] == 0.0
    assert s["by_condition"]["nominal"] == pytest.approx(8.0)   # 4 of 50
    assert s["overall"] == pytest.approx(8.0)                   # 16 of 200
    assert agg["overall"] == pytest.approx(100 * (4 + 1.5) * 4 / 200)   # progress counts the halves
    assert s["overall_ci95"] == wilson_ci(16, 200) and s["by_condition_ci95"]["nominal"] == wilson_ci(4, 50)
    assert s["by_task_ci95"]["carrot_in_bowl"] == wilson_ci(16, 40)
    json.dumps(agg, allow_nan=False)   # results.json stays strict JSON


def test_results_table_shows_success_beside_progress():
    agg = aggregate(_records(lambda t, c, i: 1.0 if i < 5 else 0.5, tasks=("carrot_in_bowl",),
                             conditions=("nominal",)) + [])
    agg.update(episodes=10, errored_episodes=0)
    table = markdown_table(agg)
    assert "Success rate (% of trials with score 1)" in table
    assert "| carrot_in_bowl | 75.0 | 75.0 |" in table and "| carrot_in_bowl | 50.0 | 50.0 |" in table
    assert "success rate 50.0% (95% Wilson CI 23.7-76.3)" in table
    old = {k: v for k, v in agg.items() if k != "success_rate"}   # results written before success rates
    assert "Success rate" not in markdown_table(old) and "Overall progress 75.0" in markdown_table(old)


# --- old results (the committed references) ------------------------------------------------------------

@pytest.fixture(scope="module")
def reference():
    """noop's committed results as a writer from before success rates left them (no success_rate block)."""
    results, results_dir = load_results(str(SUBMISSIONS_DIR / "noop"))
    results = copy.deepcopy(results)
    results["aggregate"].pop("success_rate", None)
    return results, results_dir


def test_committed_results_lack_the_block_and_still_validate(reference):
    results, results_dir = reference
    assert "success_rate" not in results["aggregate"]   # as written before success rates
    validate_results(results, results_dir)


def test_a_recorded_success_block_must_be_exact(reference):
    results, results_dir = reference
    with_block = copy.deepcopy(results)
    with_block["aggregate"]["success_rate"] = success_block(results["per_episode"])
    validate_results(with_block, results_dir)
    assert content_sha256(with_block) == content_sha256(results)   # derived: the same content either way
    with_block["aggregate"]["success_rate"]["overall"] = 12.5
    with pytest.raises(SubmissionError, match=r"aggregate\.success_rate\.overall is 12\.5 but per_episode gives 0\.0"):
        validate_results(with_block, results_dir)


# --- the board ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def board():
    return build_board([
        sup.synthetic_entry(1, "half done", lambda t, c, i: 1.0 if i < 5 else 0.5),
        sup.synthetic_entry(2, "never done", lambda t, c, i: 0.5),
    ])


def test_board_ranks_by_progress_and_shows_success(board):
    first, second = board.ranked
    assert first.entry.name == "half done" and first.summary.success == 50.0
    assert tuple(first.summary.success_ci) == tuple(wilson_ci(100, 200))
    assert second.summary.success == 0.0 and second.summary.overall == 50.0   # progress ranks
    assert first.summary.success_by_condition["lighting"] == 50.0 and first.summary.success_by_task["plate_stack"] == 50.0
    row = json.loads(format_json(board))["ranked"][0]
    assert row["success_rate"] == 50.0 and row["success_rate_ci95"] == list(wilson_ci(100, 200))
    assert row["success_by_condition_ci95"]["nominal"] == list(wilson_ci(25, 50))


def test_show_and_render_have_the_success_column(board):
    lo, hi = wilson_ci(100, 200)
    cell = f"50.0 [{lo:.1f}, {hi:.1f}]"
    for text, shown in ((format_text(board), cell), (format_markdown(board), md_escape(cell)),
                        (html_page(board), cell)):
        assert "success % [95% CI]" in text and shown in text and "Wilson" in text
    assert 'id="success-by-task"' in html_page(board)


def test_help_names_the_success_rate():
    from slim_envs.cli import build_parser
    text = " ".join(build_parser().format_help().split())
    assert "success rate (% of trials that scored 1, 95% Wilson interval)" in text
