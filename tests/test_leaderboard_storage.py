"""The leaderboard database on SQLite and (when a server can be started here) PostgreSQL: schema
migrations, concurrent submissions from two processes, and what a stored entry keeps."""
from __future__ import annotations

import multiprocessing
import uuid

import numpy as np
import pytest
import sqlalchemy as sa

import test_leaderboard_support as sup
from slim_envs.leaderboard import migrations
from slim_envs.leaderboard.connect import database, open_db
from slim_envs.leaderboard.db import make_engine
from slim_envs.leaderboard.schema import metadata
from slim_envs.leaderboard.storage import DuplicateSubmission, episode_records, insert_submission, list_entries
from slim_envs.leaderboard.validate import load_results, validate_results

RACERS, PER_RACER = 2, 3


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return sup.sample_run(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="module")
def postgres():
    with sup.postgres_server() as (url, reason):
        yield url, reason


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'board.sqlite'}"
    url, reason = request.getfixturevalue("postgres")
    if url is None:
        pytest.skip(f"PostgreSQL: {reason}")
    return sup.new_postgres_database(url, f"lb_{uuid.uuid4().hex[:12]}")


@pytest.fixture()
def opened():
    """open_db whose engines are disposed (their connections closed) when the test ends."""
    engines = []

    def open_(url):
        engines.append(open_db(url))
        return engines[-1]
    yield open_
    for engine in engines:
        engine.dispose()


def _submit(url: str, results_dir, **kw) -> int:
    results, rdir = load_results(results_dir)
    with database(url) as engine:
        return insert_submission(engine, validate_results(results, rdir, allow_partial=True), **kw)


def test_a_new_database_is_at_the_latest_version_and_matches_the_schema(db_url, opened):
    engine = opened(db_url)
    inspector = sa.inspect(engine)
    for name, table in metadata.tables.items():
        assert {c["name"] for c in inspector.get_columns(name)} == set(table.columns.keys()), name
    with engine.connect() as conn:
        assert migrations.current_version(conn) == migrations.SCHEMA_VERSION
        versions = conn.execute(sa.select(migrations.schema_version.c.version)).scalars().all()
    assert versions == list(range(1, migrations.SCHEMA_VERSION + 1))
    opened(db_url)   # opening again migrates nothing and fails nothing
    with engine.connect() as conn:
        assert migrations.current_version(conn) == migrations.SCHEMA_VERSION


def test_an_old_version_database_is_upgraded_keeping_its_entries(db_url, run_dir, opened):
    old = make_engine(db_url)
    assert migrations.upgrade(old, target=1) == 1
    # An entry as version 1 stored it (no action-log column, no logs table).
    with old.begin() as conn:
        assert not sa.inspect(conn).has_table("action_logs")
        conn.execute(sa.text(
            "INSERT INTO submissions (name, notes, policy_spec, policy_json, uses_privileged, protocol_version, "
            "grid_tasks, grid_conditions, grid_trials, partial, assets_match, deviations, assets_sha256, "
            "package_sha256, mujoco_version, content_sha256, results_json, submitted_at) VALUES ('v1 entry', '', "
            "'noop', '{}', false, 1, '[\"carrot_in_bowl\"]', '[\"nominal\"]', 1, true, true, '[]', :h, :h, '4.0.1', "
            ":h, '{}', '2026-01-01T00:00:00+00:00')"), {"h": "0" * 64})
        old_id = conn.execute(sa.text("SELECT id FROM submissions")).scalar_one()
        conn.execute(sa.text(
            "INSERT INTO episodes (submission_id, task, condition, trial, seed, perturbation_seed, policy_seed, score, "
            "milestones_json, steps, layout_digest, final_state_digest) VALUES (:id, 'carrot_in_bowl', 'nominal', 0, "
            "'1', '2', '3', 0.5, '{}', 300, :h, :h)"), {"h": "0" * 64, "id": old_id})
    old.dispose()
    engine = opened(db_url)
    with engine.connect() as conn:
        assert migrations.current_version(conn) == migrations.SCHEMA_VERSION
    (kept,) = list_entries(engine)
    assert kept.name == "v1 entry" and not kept.has_action_logs
    assert kept.scores == {("carrot_in_bowl", "nominal", 0): 0.5}
    # The upgraded database takes new entries with their action logs.
    new_id = _submit(db_url, run_dir, name="after upgrade")
    assert [e.name for e in list_entries(engine)] == ["v1 entry", "after upgrade"]
    assert all(r["actions"] is not None for r in episode_records(engine, new_id))


def test_a_newer_database_than_the_code_is_refused(tmp_path, opened):
    url = f"sqlite:///{tmp_path / 'future.sqlite'}"
    engine = opened(url)
    with engine.begin() as conn:
        conn.execute(migrations.schema_version.insert().values(version=99, description="future", applied_at="x"))
    with pytest.raises(RuntimeError, match="schema version 99, newer than this slim-envs knows"):
        opened(url)


def test_a_stored_entry_keeps_episodes_and_exact_action_logs(db_url, run_dir, opened):
    entry_id = _submit(db_url, run_dir, name="expert", notes="n")
    results = sup.load(run_dir)
    stored = {(r["task"], r["condition"], r["trial"]): r for r in episode_records(opened(db_url), entry_id)}
    assert len(stored) == len(results["per_episode"])
    for rec in results["per_episode"]:
        got = stored[(rec["task"], rec["condition"], rec["trial"])]
        assert got["seed"] == str(rec["seed"]) and got["score"] == rec["score"]
        assert got["milestones"] == rec["milestones"] and got["final_state_digest"] == rec["final_state_digest"]
        np.testing.assert_array_equal(got["actions"], np.load(run_dir / rec["actions_path"]))
    with pytest.raises(DuplicateSubmission, match=f"already on the board as entry {entry_id}"):
        _submit(db_url, run_dir, name="again")


def _racer(url: str, results_dir: str, names: list[str], barrier) -> None:
    subs = []
    for name in names:
        results, rdir = load_results(results_dir)
        subs.append((name, validate_results(sup.renamed(results, name), rdir, allow_partial=True)))
    with database(url) as engine:
        barrier.wait(timeout=120)   # validated and connected; now all write at once
        for name, sub in subs:
            insert_submission(engine, sub, name=name)


def test_submissions_racing_from_two_processes_all_land_intact(db_url, run_dir, opened):
    # The database is new: the racers also race to create its schema.
    ctx = multiprocessing.get_context("spawn")
    barrier = ctx.Barrier(RACERS)
    names = [[f"racer{i}-{k}" for k in range(PER_RACER)] for i in range(RACERS)]
    procs = [ctx.Process(target=_racer, args=(db_url, str(run_dir), n, barrier)) for n in names]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=180)
    assert [p.exitcode for p in procs] == [0] * RACERS
    engine = opened(db_url)
    entries = list_entries(engine)
    assert sorted(e.name for e in entries) == sorted(n for group in names for n in group)
    expected = {(r["task"], r["condition"], r["trial"]): r["score"] for r in sup.load(run_dir)["per_episode"]}
    n_episodes = len(expected)
    for e in entries:
        assert e.scores == expected
        assert sum(r["actions"] is not None for r in episode_records(engine, e.id)) == n_episodes


def test_the_default_database_is_the_ignored_file_at_the_repository_top(monkeypatch):
    from slim_envs.leaderboard.db import DB_ENV, default_url
    monkeypatch.delenv(DB_ENV, raising=False)
    assert default_url().endswith("/leaderboard/leaderboard.sqlite") and default_url().startswith("sqlite:///")
    monkeypatch.setenv(DB_ENV, "sqlite:///elsewhere.sqlite")
    assert default_url() == "sqlite:///elsewhere.sqlite"



def test_an_entry_of_an_older_protocol_is_listed_apart_and_does_not_block_the_references(tmp_path):
    """A board made by an older slim-envs keeps its rows and shows them apart with the reason; seeding
    looks for entries of the current protocol, not for any entry."""
    from slim_envs.leaderboard.references import reference_dirs, seed_references
    from slim_envs.leaderboard.schema import submissions
    engine = open_db(f"sqlite:///{tmp_path / 'old.sqlite'}")
    try:
        assert seed_references(engine) == len(reference_dirs())
        assert seed_references(engine) == 0                      # current entries: nothing to seed
        with engine.begin() as conn:
            conn.execute(sa.update(submissions).values(protocol_version=1))
        old = list_entries(engine)
        assert old and all(not e.ranked for e in old)
        assert all(any("protocol version 1: its episodes are not comparable" in d for d in e.deviations) for e in old)
        # No current entry now, so seeding runs again; the old rows hold the same content, so each
        # reference is refused as a duplicate and nothing is stored twice.
        assert seed_references(engine) == 0 and len(list_entries(engine)) == len(old)
    finally:
        engine.dispose()
