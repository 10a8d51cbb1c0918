"""Database engines and write transactions that concurrent submitters cannot corrupt or lose.

SQLite (the default): WAL journal (readers never block the writer), a busy timeout (a writer waits for
the lock instead of failing) and BEGIN IMMEDIATE for every transaction, so the write lock is taken at
the start rather than upgraded halfway (the upgrade is what deadlocks two writers into "database is
locked"). A write that still meets a lock is retried with backoff. PostgreSQL needs none of this; its
unique constraint on the content hash settles two racing identical submissions. Opening the board
(migrations, reference entries) is ``slim_envs.leaderboard.connect``.
"""
from __future__ import annotations

import os
import random
import time
from pathlib import Path

import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.exc import OperationalError

from slim_envs.extras import require
from slim_envs.locations import data_home

BUSY_TIMEOUT_S = 30.0
RETRIES = 6
DB_ENV = "SLIM_LEADERBOARD_DB"
_JITTER = random.Random()   # backoff jitter only; never touches results


def default_url() -> str:
    """$SLIM_LEADERBOARD_DB, else the SQLite file leaderboard.sqlite in ``locations.data_home()`` (the
    checkout's leaderboard/, or the user's data directory for an installed package)."""
    if os.environ.get(DB_ENV):
        return os.environ[DB_ENV]
    return f"sqlite:///{data_home() / 'leaderboard.sqlite'}"


def _setup_sqlite(engine: sa.Engine) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn, _record):
        # Hand transaction control to SQLAlchemy's "begin" event below (pysqlite would otherwise issue a
        # deferred BEGIN of its own before the first write).
        dbapi_conn.isolation_level = None
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
        cur.execute("PRAGMA journal_mode = WAL")
        cur.execute("PRAGMA foreign_keys = ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn):
        conn.exec_driver_sql("BEGIN IMMEDIATE")


def make_engine(url: str | None = None) -> sa.Engine:
    url = sa.make_url(url or default_url())
    if url.get_backend_name() == "sqlite":
        if url.database and url.database != ":memory:":
            Path(url.database).parent.mkdir(parents=True, exist_ok=True)
        engine = sa.create_engine(url, connect_args={"timeout": BUSY_TIMEOUT_S})
        _setup_sqlite(engine)
        return engine
    if url.get_driver_name() == "psycopg":
        require("db", f"the database URL {url.render_as_string(hide_password=True)!r}")
    return sa.create_engine(url, pool_pre_ping=True)


def _is_lock_error(exc: OperationalError) -> bool:
    text = str(exc.orig).lower()
    return "locked" in text or "busy" in text


def with_retry(fn, retries: int = RETRIES):
    """Run ``fn`` (one whole transaction), again after a lock error, with jittered exponential backoff."""
    for attempt in range(retries + 1):
        try:
            return fn()
        except OperationalError as exc:
            if attempt == retries or not _is_lock_error(exc):
                raise
            time.sleep(0.05 * 2 ** attempt * (1 + _JITTER.random()))
    raise AssertionError("unreachable")
