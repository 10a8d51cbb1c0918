"""Opening the board: an engine on an up-to-date database (``db``), migrated (``migrations``), and the
default board of a fresh clone seeded with the committed reference entries (``references``)."""
from __future__ import annotations

import contextlib
import os

import sqlalchemy as sa

from slim_envs.leaderboard.db import DB_ENV, make_engine, with_retry
from slim_envs.leaderboard.migrations import upgrade
from slim_envs.leaderboard.references import record_reference_verifications, seed_references


def open_db(url: str | None = None) -> sa.Engine:
    """An engine on an up-to-date database (created or migrated on first use)."""
    engine = make_engine(url)
    try:
        with_retry(lambda: upgrade(engine))
        if url is None and not os.environ.get(DB_ENV):
            # The default board of a fresh clone starts from the committed reference entries, with the
            # outcome of their committed replays (a board seeded before those existed gets them too).
            seed_references(engine)
            record_reference_verifications(engine)
    except BaseException:
        engine.dispose()
        raise
    return engine


@contextlib.contextmanager
def database(url: str | None = None):
    """``open_db`` for the length of a ``with`` block; its connections are closed at the end."""
    engine = open_db(url)
    try:
        yield engine
    finally:
        engine.dispose()
