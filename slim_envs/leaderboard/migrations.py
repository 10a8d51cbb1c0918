"""Versioned schema: ordered migration functions and the schema_version table that records them.

Migration N turns a version N-1 database into version N. Each migration spells out its own tables
(a frozen copy, never the current ``schema`` module), so upgrading an old database replays exactly what
that version created; ``schema.py`` must equal the result of applying all of them (a test checks it).
``upgrade`` runs pending migrations in one transaction: SQLite takes its write lock at BEGIN IMMEDIATE
(see ``db``), PostgreSQL an advisory lock, so two processes opening a new database never both migrate it.
"""
from __future__ import annotations

import datetime as dt

import sqlalchemy as sa

# A fixed key for pg_advisory_xact_lock: "slim" in ASCII.
_PG_LOCK_KEY = 0x736C696D

_version_meta = sa.MetaData()
schema_version = sa.Table(
    "schema_version", _version_meta,
    sa.Column("version", sa.Integer, primary_key=True, autoincrement=False),
    sa.Column("description", sa.String(200), nullable=False),
    sa.Column("applied_at", sa.String(32), nullable=False),
)


def m001_submissions_and_episodes(conn) -> None:
    """Submissions with their provenance, and one row per episode."""
    meta = sa.MetaData()
    sa.Table(
        "submissions", meta,
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("notes", sa.Text, nullable=False),
        sa.Column("policy_spec", sa.Text, nullable=False),
        sa.Column("policy_json", sa.Text, nullable=False),
        sa.Column("uses_privileged", sa.Boolean, nullable=False),
        sa.Column("protocol_version", sa.Integer, nullable=False),
        sa.Column("grid_tasks", sa.Text, nullable=False),          # JSON list
        sa.Column("grid_conditions", sa.Text, nullable=False),     # JSON list
        sa.Column("grid_trials", sa.Integer, nullable=False),
        sa.Column("partial", sa.Boolean, nullable=False),
        sa.Column("assets_match", sa.Boolean, nullable=False),
        sa.Column("deviations", sa.Text, nullable=False),          # JSON list of plain-words reasons
        sa.Column("assets_sha256", sa.String(64), nullable=False),
        sa.Column("package_sha256", sa.String(64), nullable=False),
        sa.Column("package_version", sa.String(40)),
        sa.Column("mujoco_version", sa.String(40), nullable=False),
        sa.Column("model_size_m", sa.Float),
        sa.Column("latency_ms", sa.Float),
        sa.Column("content_sha256", sa.String(64), nullable=False, unique=True),
        sa.Column("results_json", sa.Text, nullable=False),        # the submitted file, for provenance
        sa.Column("submitted_at", sa.String(32), nullable=False),  # ISO 8601 UTC
    )
    sa.Table(
        "episodes", meta,
        sa.Column("submission_id", sa.Integer, sa.ForeignKey("submissions.id", ondelete="CASCADE"),
                  primary_key=True),
        sa.Column("task", sa.String(64), primary_key=True),
        sa.Column("condition", sa.String(64), primary_key=True),
        sa.Column("trial", sa.Integer, primary_key=True, autoincrement=False),
        # Seeds are unsigned 64-bit: wider than a signed BIGINT, so they are kept as decimal text.
        sa.Column("seed", sa.String(20), nullable=False),
        sa.Column("perturbation_seed", sa.String(20), nullable=False),
        sa.Column("policy_seed", sa.String(20), nullable=False),
        sa.Column("score", sa.Float, nullable=False),
        sa.Column("milestones_json", sa.Text, nullable=False),
        sa.Column("steps", sa.Integer, nullable=False),
        sa.Column("error", sa.Text),
        sa.Column("layout_digest", sa.String(64), nullable=False),
        sa.Column("final_state_digest", sa.String(64), nullable=False),
        sa.Column("wall_time_s", sa.Float),
    )
    meta.create_all(conn)


def m002_action_logs_and_verifications(conn) -> None:
    """Action logs as blobs (so verify needs nothing but the database) and the verify history."""
    meta = sa.MetaData()
    sa.Table("episodes", meta,   # referenced by the foreign key below; not created here
             *[sa.Column(c, t, primary_key=True) for c, t in
               (("submission_id", sa.Integer), ("task", sa.String(64)), ("condition", sa.String(64)),
                ("trial", sa.Integer))])
    sa.Table("submissions", meta, sa.Column("id", sa.Integer, primary_key=True))
    sa.Table(
        "action_logs", meta,
        sa.Column("submission_id", sa.Integer, primary_key=True),
        sa.Column("task", sa.String(64), primary_key=True),
        sa.Column("condition", sa.String(64), primary_key=True),
        sa.Column("trial", sa.Integer, primary_key=True, autoincrement=False),
        sa.Column("actions_npy", sa.LargeBinary, nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.ForeignKeyConstraint(["submission_id", "task", "condition", "trial"],
                                ["episodes.submission_id", "episodes.task", "episodes.condition", "episodes.trial"],
                                ondelete="CASCADE"),
    )
    sa.Table(
        "verifications", meta,
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("submission_id", sa.Integer, sa.ForeignKey("submissions.id", ondelete="CASCADE"),
                  nullable=False, index=True),
        sa.Column("verified_at", sa.String(32), nullable=False),
        sa.Column("ok", sa.Boolean, nullable=False),
        sa.Column("episodes_checked", sa.Integer, nullable=False),
        sa.Column("mismatches", sa.Integer, nullable=False),
        sa.Column("package_sha256", sa.String(64), nullable=False),
        sa.Column("report_json", sa.Text, nullable=False),
    )
    meta.create_all(conn, tables=[meta.tables["action_logs"], meta.tables["verifications"]])
    # Entries stored by version 1 have no logs: the default keeps them valid and says so.
    conn.execute(sa.text("ALTER TABLE submissions ADD COLUMN has_action_logs BOOLEAN NOT NULL DEFAULT FALSE"))


MIGRATIONS = (m001_submissions_and_episodes, m002_action_logs_and_verifications)
SCHEMA_VERSION = len(MIGRATIONS)


def current_version(conn) -> int:
    if not sa.inspect(conn).has_table("schema_version"):
        return 0
    return int(conn.execute(sa.select(sa.func.max(schema_version.c.version))).scalar() or 0)


def upgrade(engine, target: int | None = None) -> int:
    """Apply pending migrations up to ``target`` (default: the latest); returns the version reached."""
    target = SCHEMA_VERSION if target is None else target
    with engine.begin() as conn:
        if conn.dialect.name == "postgresql":
            conn.execute(sa.text("SELECT pg_advisory_xact_lock(:key)"), {"key": _PG_LOCK_KEY})
        _version_meta.create_all(conn, checkfirst=True)
        current = current_version(conn)
        if current > SCHEMA_VERSION:
            raise RuntimeError(f"the leaderboard database has schema version {current}, newer than this "
                               f"slim-envs knows ({SCHEMA_VERSION}); upgrade slim-envs to use it")
        for version in range(current + 1, target + 1):
            migration = MIGRATIONS[version - 1]
            migration(conn)
            conn.execute(schema_version.insert().values(
                version=version, description=migration.__doc__.strip().splitlines()[0][:200],
                applied_at=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")))
        return max(current, target)
