"""Bounds on the text a submitter chooses (entry name and notes): every board prints it in a table cell.

A name is one line of at most MAX_NAME_CHARS printable characters, notes one line of at most
MAX_NOTES_CHARS: a newline would fake a table row, a control character could drive the terminal, and an
unbounded name would make `show` print whatever size it was given.
"""
from __future__ import annotations

MAX_NAME_CHARS = 64
MAX_NOTES_CHARS = 500


def check_text(kind: str, text: str, limit: int, *, empty_ok: bool) -> str:
    """``text`` stripped, or ValueError in one sentence saying what is wrong with it."""
    text = str(text).strip()
    if not text and not empty_ok:
        raise ValueError(f"the entry {kind} is empty; give one with --{kind}")
    if len(text) > limit:
        raise ValueError(f"the entry {kind} has {len(text)} characters; at most {limit} are allowed")
    bad = next((ch for ch in text if not ch.isprintable()), None)
    if bad is not None:
        what = "a line break" if bad in "\r\n\v\f\u2028\u2029" else f"the control character {bad!r}"
        raise ValueError(f"the entry {kind} contains {what}; it must be one line of printable text")
    return text


def check_name(name: str) -> str:
    return check_text("name", name, MAX_NAME_CHARS, empty_ok=False)


def check_notes(notes: str) -> str:
    return check_text("notes", notes, MAX_NOTES_CHARS, empty_ok=True)


def cell_text(text, limit: int = MAX_NAME_CHARS) -> str:
    """Stored text for display: one line, control characters as spaces, cut to ``limit`` characters.
    Submit refuses longer or multi-line text, but a database written by an older version (or by hand)
    may hold anything, and every format must still print one short line per cell."""
    text = str(text)[: limit * 4]   # no need to scan megabytes to show 64 characters
    flat = " ".join("".join(ch if ch.isprintable() else " " for ch in text).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."
