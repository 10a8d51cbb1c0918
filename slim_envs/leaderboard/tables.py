"""The board as a plain-text table, a Markdown table or JSON (``show --format``; render's Markdown)."""
from __future__ import annotations

import json
import re

from slim_envs.leaderboard.board import PRIVILEGED_MARK, Board, Row
from slim_envs.leaderboard.names import MAX_NOTES_CHARS, cell_text

DASH = "-"
UNVERIFIABLE_TITLE = "Unverifiable (no action logs: no score can be replayed; not ranked)"
UNVERIFIED_TITLE = ("Not yet verified (complete, with action logs; ranked once `slim-envs leaderboard verify ID` "
                    "replays them to their records)")
FAILED_TITLE = "Failed verification (the replay of the action logs did not match the records; not ranked)"
APART_TITLE = "Shown apart (partial grid, off-protocol observations or other assets; not ranked)"

LEGEND = (f"{PRIVILEGED_MARK}: the policy used privileged observations (object poses), which learned policies "
          "must not. Progress = 100 x mean trial score (the ranking); [lo, hi] is a 95% bootstrap interval "
          "resampling trials (all conditions of a trial together). success = % of trials with score 1 (task "
          "completed), with a 95% Wilson score interval. replay: whether `slim-envs leaderboard verify` (or `submit "
          "--verify`) reproduced every episode from its action log; only entries it did are ranked.")


def _num(x, fmt: str = ".1f") -> str:
    return DASH if x is None else format(x, fmt)


EXTENDED_TITLE = "Extended grid (its own conditions; not ranked)"


def columns(board: Board, apart: bool, conditions=None) -> list[tuple[str, callable]]:
    """(header, row -> cell text) for one section of the board (``conditions``: its condition columns, the
    ranked grid's by default); user text is returned raw here and escaped by each output format."""
    cols = [("rank", lambda r: DASH if r.rank is None else str(r.rank)),
            ("id", lambda r: str(r.entry.id)),
            ("name", lambda r: cell_text(r.entry.name)),
            (PRIVILEGED_MARK, lambda r: PRIVILEGED_MARK if r.entry.uses_privileged else ""),
            ("overall [95% CI]", lambda r: f"{r.summary.overall:.1f} [{r.summary.overall_ci[0]:.1f}, "
                                           f"{r.summary.overall_ci[1]:.1f}]"),
            ("success % [95% CI]", lambda r: f"{r.summary.success:.1f} [{r.summary.success_ci[0]:.1f}, "
                                             f"{r.summary.success_ci[1]:.1f}]")]
    for cond in board.conditions if conditions is None else conditions:
        cols.append((cond, lambda r, c=cond: _num(r.summary.by_condition.get(c))))
    cols += [("size (M)", lambda r: _num(r.entry.model_size_m, "g")),
             ("latency (ms)", lambda r: _num(r.entry.latency_ms, "g")),
             ("episodes", lambda r: f"{len(r.entry.scores)}" + (f" ({r.entry.errored} err)" if r.entry.errored else "")),
             ("replay", Row.replay)]
    if apart:
        cols.append(("shown apart because", lambda r: cell_text("; ".join(apart_reasons(r)), 200)))
    return cols


def apart_reasons(row: Row) -> list[str]:
    reasons = list(row.entry.deviations)
    if not row.entry.has_action_logs:
        reasons.append("unverifiable: no action logs")
    elif row.entry.verified is False:
        reasons.append(f"verification failed: {row.entry.verification_note}")
    elif row.entry.verified is None:
        reasons.append(f"not yet verified: `slim-envs leaderboard verify {row.entry.id}` replays it")
    return reasons


def sections(board: Board) -> list[tuple[str, list[Row], tuple | None]]:
    """(title, rows, condition columns or None for the ranked grid's) of every non-empty section after the
    ranked one, in the order every format shows them."""
    out = [(UNVERIFIED_TITLE, board.unverified, None), (FAILED_TITLE, board.failed, None),
           (APART_TITLE, board.apart, None), (UNVERIFIABLE_TITLE, board.unverifiable, None),
           (EXTENDED_TITLE, board.extended, board.extended_conditions)]
    return [s for s in out if s[1]]


def _text_section(board: Board, rows: list[Row], apart: bool, conditions=None) -> list[str]:
    cols = columns(board, apart, conditions)
    cells = [[h for h, _ in cols]] + [[fn(r) for _, fn in cols] for r in rows]
    widths = [max(len(line[i]) for line in cells) for i in range(len(cols))]
    out = ["  ".join(cell.ljust(w) for cell, w in zip(line, widths)).rstrip() for line in cells]
    out.insert(1, "  ".join("-" * w for w in widths))
    return out


def format_text(board: Board) -> str:
    if not board.rows:
        return "the leaderboard is empty; add an entry with `slim-envs leaderboard submit OUT/results.json`"
    out = ["Ranked (whole protocol, current assets):"]
    out += _text_section(board, board.ranked, False) if board.ranked else ["  (none yet)"]
    for title, rows, conditions in sections(board):
        out += ["", f"{title}:"] + _text_section(board, rows, True, conditions)
    out += ["", LEGEND]
    return "\n".join(out)


_ENTITY_LIKE = re.compile(r"&(?=#?\w+;)")


def md_escape(text: str) -> str:
    """User text safe inside a Markdown table cell, and readable as plain text: only what could open
    something is quoted. ``<`` (a tag) becomes ``&lt;``, an ``&`` that would read as an entity becomes
    ``&amp;``, pipes, brackets, backticks and emphasis characters get a backslash. ``>`` (``->``, ``>=``),
    a lone ``&`` and quotes (``it's``) stay as they are: none opens anything inside a line, and an entity
    shows literally in a plain-text reader, in code and in some viewers (HTML escaping is the page's)."""
    text = _ENTITY_LIKE.sub("&amp;", " ".join(str(text).split())).replace("<", "&lt;")
    return re.sub(r"([\\|*_`\[\]])", r"\\\1", text)


def _md_section(board: Board, rows: list[Row], apart: bool, conditions=None) -> list[str]:
    cols = columns(board, apart, conditions)
    out = ["| " + " | ".join(h for h, _ in cols) + " |",
           "|" + "|".join("---" if h in ("name", "shown apart because") else "---:" for h, _ in cols) + "|"]
    for r in rows:
        out.append("| " + " | ".join(md_escape(fn(r)) for _, fn in cols) + " |")
    return out


def format_markdown(board: Board) -> str:
    out = ["## slim-bench leaderboard", "", "### Ranked (whole protocol, current assets)", ""]
    out += _md_section(board, board.ranked, False) if board.ranked else ["No ranked entries yet."]
    for title, rows, conditions in sections(board):
        out += ["", f"### {title}", ""] + _md_section(board, rows, True, conditions)
    notes = [r for r in board.rows if r.entry.notes]
    if notes:
        out += ["", "Notes:", ""] + [f"- {r.entry.id} {md_escape(cell_text(r.entry.name))}: "
                                     f"{md_escape(cell_text(r.entry.notes, MAX_NOTES_CHARS))}"
                                     for r in notes]
    out += ["", LEGEND]   # our own text: its backticks are meant as code
    return "\n".join(out) + "\n"


def format_json(board: Board) -> str:
    return json.dumps(board.as_dict(), indent=1)
