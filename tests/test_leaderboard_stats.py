"""Board statistics: paired bootstrap intervals, the paired sign-flip test, compare's verdict, ranking."""
from __future__ import annotations

import numpy as np
import pytest

import test_leaderboard_support as sup
from slim_envs.leaderboard.board import build_board
from slim_envs.leaderboard.compare import verdict
from slim_envs.leaderboard.grid import Grid, protocol_grid
from slim_envs.leaderboard.stats import compare, sign_flip_p, summarize

GRID = protocol_grid()


def test_summary_figures_match_the_grid_and_intervals_contain_them():
    scores = {k: (1.0 if k[2] < 7 else 0.5 if k[1] == "nominal" else 0.0) for k in GRID.keys()}
    s = summarize(scores, GRID)
    expected = 100 * np.mean(list(scores.values()))
    assert s.overall == pytest.approx(expected)
    assert s.by_condition["nominal"] == pytest.approx(85.0) and s.by_condition["lighting"] == pytest.approx(70.0)
    assert s.overall_ci[0] < s.overall < s.overall_ci[1]
    assert s.grid["wipe_board"]["background"] == pytest.approx(70.0)
    assert summarize(scores, GRID) == s   # a fixed seed: the same board every time


def test_an_all_equal_grid_has_a_zero_width_interval():
    s = summarize({k: 0.5 for k in GRID.keys()}, GRID)
    assert s.overall == 50.0 and s.overall_ci == (50.0, 50.0)


def test_resampling_keeps_the_conditions_of_a_trial_together():
    # Every condition scores the same per trial: resampling whole trials gives every condition the very
    # same bootstrap interval; resampling episodes independently would not.
    scores = {(t, c, i): float(i % 2) for t, c, i in GRID.keys()}
    s = summarize(scores, GRID)
    assert len(set(s.by_condition_ci.values())) == 1
    assert s.by_condition_ci["nominal"] == s.overall_ci


@pytest.mark.parametrize("diffs, p", [([1, 1, 1, 1, 1], 2 / 32), ([0, 0, 0], 1.0), ([1, -1], 1.0),
                                      ([0.5, 0.5, 0, 1], 2 / 8)])
def test_sign_flip_p_is_exact_for_few_pairs(diffs, p):
    assert sign_flip_p(np.array(diffs, float)) == pytest.approx(p)


def test_a_constant_paired_difference_has_a_zero_width_interval_and_is_resolved():
    # Trials vary a lot, but A beats B by 0.5 on every trial: pairing removes the trial-to-trial spread.
    b = {k: 0.5 * (k[2] % 2) for k in GRID.keys()}
    a = {k: v + 0.5 for k, v in b.items()}
    c = compare(a, GRID, b, GRID)
    assert c.diff == pytest.approx(50.0) and c.ci == (50.0, 50.0)
    assert c.units == 50 and c.a_better == 50 and c.p < 1e-3 and c.resolved
    assert verdict(c, "A", "B").startswith("The grid resolves the difference: A is ahead of B by 50.0")


def test_a_small_noisy_difference_is_not_resolved_and_says_how_many_trials_would_be():
    b = {k: float((k[2] + len(k[1])) % 2) for k in GRID.keys()}
    a = dict(b)
    a[("carrot_in_bowl", "nominal", 0)] = 1.0 - b[("carrot_in_bowl", "nominal", 0)]
    a[("plate_stack", "lighting", 3)] = 1.0 - b[("plate_stack", "lighting", 3)]
    c = compare(a, GRID, b, GRID)
    assert not c.resolved and c.ci[0] <= 0.0 <= c.ci[1]
    text = verdict(c, "A", "B")
    assert text.startswith("The grid does not resolve the difference") and "trials per task" in text


def test_too_few_trials_are_named_as_the_reason():
    small = Grid(("carrot_in_bowl",), ("nominal", "lighting"), 2)
    c = compare({k: 1.0 for k in small.keys()}, small, {k: 0.0 for k in small.keys()}, small)
    assert c.diff == 100.0 and c.p == 0.5 and not c.resolved
    assert "the smallest possible p is 0.5); at least 6 are needed" in verdict(c, "A", "B")


def test_identical_entries_have_nothing_to_resolve():
    a = {k: 1.0 for k in GRID.keys()}
    c = compare(a, GRID, dict(a), GRID)
    assert c.diff == 0.0 and c.p == 1.0
    assert "score the same on every one of the 50 shared trials" in verdict(c, "A", "B")


def test_compare_uses_only_the_shared_trials():
    small = Grid(("carrot_in_bowl",), ("nominal", "lighting"), 3)
    a = {k: 1.0 for k in GRID.keys()}
    b = {k: 0.0 for k in small.keys()}
    c = compare(a, GRID, b, small)
    assert c.grid == small and c.units == 3 and c.diff == 100.0
    with pytest.raises(ValueError, match="share no episode"):
        other = Grid(("wipe_board",), ("nominal",), 1)
        compare(b, small, {k: 1.0 for k in other.keys()}, other)


def test_the_board_ranks_by_progress_and_shows_partial_and_other_assets_apart():
    entries = [
        sup.synthetic_entry(1, "low", lambda t, c, i: 0.0),
        sup.synthetic_entry(2, "high", lambda t, c, i: 1.0, uses_privileged=True),
        sup.synthetic_entry(3, "mid-a", lambda t, c, i: 0.5),
        sup.synthetic_entry(4, "mid-b", lambda t, c, i: 0.5),
        sup.synthetic_entry(5, "partial", lambda t, c, i: 1.0, grid=Grid(("carrot_in_bowl",), ("nominal",), 2),
                            partial=True, deviations=["partial grid"]),
        sup.synthetic_entry(6, "old assets", lambda t, c, i: 1.0, assets_match=False, deviations=["other assets"]),
    ]
    board = build_board(entries)
    assert [(r.rank, r.entry.name) for r in board.ranked] == [(1, "high"), (2, "mid-a"), (2, "mid-b"), (4, "low")]
    assert {r.entry.name for r in board.apart} == {"partial", "old assets"}
    assert all(r.rank is None for r in board.apart)
    as_dict = board.as_dict()
    assert as_dict["ranked"][0]["uses_privileged"] is True and as_dict["ranked"][0]["overall"] == 100.0
