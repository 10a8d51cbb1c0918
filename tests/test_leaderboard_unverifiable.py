"""The board ranks only what verify can check, and submitted text cannot bloat or forge its tables."""
from __future__ import annotations

import copy
import json

import pytest

import tests.test_leaderboard_support as sup
from slim_envs.leaderboard import tables
from slim_envs.leaderboard.board import build_board
from slim_envs.leaderboard.render import html_page
from tests.helpers.cli import run_cli


def _board():
    return build_board([
        sup.synthetic_entry(1, "checkable", lambda t, c, i: 0.5),
        # Every score raised to 1 (the aggregate recomputed from them), and no action log to replay.
        sup.synthetic_entry(2, "forged", lambda t, c, i: 1.0, has_action_logs=False),
        sup.synthetic_entry(3, "partial", lambda t, c, i: 1.0, partial=True, deviations=["partial grid"]),
    ])


def test_an_entry_without_action_logs_is_never_ranked_above_a_checkable_one():
    board = _board()
    assert [(r.rank, r.entry.name) for r in board.ranked] == [(1, "checkable")]
    assert [r.entry.name for r in board.unverifiable] == ["forged"] and board.unverifiable[0].rank is None
    assert [r.entry.name for r in board.apart] == ["partial"]


def test_every_format_lists_the_unverifiable_entry_apart_after_the_ranked_ones():
    board = _board()
    shown = json.loads(tables.format_json(board))
    assert [r["name"] for r in shown["ranked"]] == ["checkable"]
    assert [r["name"] for r in shown["unverifiable"]] == ["forged"] and shown["unverifiable"][0]["rank"] is None
    for text in (tables.format_text(board), tables.format_markdown(board), html_page(board)):
        assert text.index("checkable") < text.index(tables.UNVERIFIABLE_TITLE.split(" (")[0]) < text.index("forged")
        assert "unverifiable: no action logs" in text


def test_a_submission_without_logs_is_stored_as_unverifiable_through_the_cli(tmp_path, tmp_path_factory):
    run_dir = sup.sample_run(tmp_path_factory.getbasetemp())
    results = copy.deepcopy(sup.load(run_dir))
    for rec in results["per_episode"]:
        rec["actions_path"] = None
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "results.json").write_text(json.dumps(results))
    db = f"sqlite:///{tmp_path / 'board.sqlite'}"
    stored = run_cli("leaderboard", "submit", bare, "--db", db, "--allow-partial", "--name", "no-logs")
    assert stored.returncode == 0, stored.stderr[-2000:]
    assert "listed as unverifiable, not ranked" in stored.stdout
    shown = run_cli("leaderboard", "show", "--db", db, "--format", "json")
    board = json.loads(shown.stdout)
    assert board["ranked"] == [] and board["shown_apart"] == []
    assert [r["name"] for r in board["unverifiable"]] == ["no-logs"]
    assert board["unverifiable"][0]["has_action_logs"] is False and board["unverifiable"][0]["replay"] == "no logs"
    text = run_cli("leaderboard", "show", "--db", db).stdout
    assert "Unverifiable" in text and "unverifiable: no action logs" in text


@pytest.mark.parametrize("flag, text, words", [
    ("--name", "x" * 100_000, "the entry name has 100000 characters; at most 64"),
    ("--name", "ok\n| 1 | fake | row |", "the entry name contains a line break"),
    ("--name", "bell\a", "the entry name contains the control character"),
    ("--name", "   ", "the entry name is empty"),
    ("--notes", "n" * 501, "the entry notes has 501 characters; at most 500"),
])
def test_names_and_notes_are_bounded_and_one_line(tmp_path, tmp_path_factory, flag, text, words):
    run_dir = sup.sample_run(tmp_path_factory.getbasetemp())
    db = f"sqlite:///{tmp_path / 'board.sqlite'}"
    run = run_cli("leaderboard", "submit", run_dir, "--db", db, "--allow-partial", flag, text)
    assert run.returncode == 2 and words in run.stderr, run.stderr[-500:]
    assert len(run.stderr) < 400   # one sentence, not the name echoed back
    assert sup.entries(db) == []


def test_text_already_stored_is_shown_on_one_bounded_line():
    """A database written by an older version (or by hand) may hold any text; every format clips it."""
    name = "y" * 10_000_000 + "\n| 9 | fake | row |"
    board = build_board([sup.synthetic_entry(1, name, lambda t, c, i: 0.5, notes="a\nb" * 1000)])
    for text in (tables.format_text(board), tables.format_markdown(board), html_page(board)):
        assert len(text) < 20_000
        assert not any(line.lstrip().startswith("| 9 | fake") for line in text.splitlines())
