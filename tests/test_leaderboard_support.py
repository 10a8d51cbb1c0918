"""Shared helpers of the leaderboard tests (no tests here): a real evaluation run made once per session,
copies of it with one thing tampered, a throwaway PostgreSQL server, and a headless Chromium.

The run is cached in this module rather than in a fixture, because a fixture imported into several test
modules would run once per module; each module wraps ``sample_run`` in its own fixture.
"""
from __future__ import annotations

import contextlib
import copy
import dataclasses
import glob
import json
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

from slim_envs.evaluation.results import aggregate, sort_records

TASK = "carrot_in_bowl"
CONDITIONS = ("nominal", "lighting")
TRIALS = 1   # two episodes keep the suite fast; the layout pairing still spans both conditions
_RUN: dict = {}


def entries(url: str) -> list:
    """The board's entries in the database at ``url``."""
    from slim_envs.leaderboard.connect import database
    from slim_envs.leaderboard.storage import list_entries
    with database(url) as engine:
        return list_entries(engine)


def sample_run(base: Path) -> Path:
    """OUT directory of a real `eval` run: the scripted expert (short episodes, real milestones, and a
    privileged policy) on carrot_in_bowl x 2 conditions x 1 trial, with action logs."""
    if "dir" not in _RUN:
        from slim_envs.evaluation.runner import EvalConfig, run_eval
        fields = {f.name for f in dataclasses.fields(EvalConfig)}
        extra = {"figures": False} if "figures" in fields else {}   # pictures are not what these tests check
        out = Path(base) / "leaderboard_sample_run"
        run_eval(EvalConfig(policy="expert", tasks=(TASK,), conditions=CONDITIONS, trials=TRIALS, out=str(out),
                            record_actions=True, **extra), show_progress=False)
        _RUN["dir"] = out
    return _RUN["dir"]


def load(run_dir: Path) -> dict:
    return json.loads((run_dir / "results.json").read_text())


def write_variant(run_dir: Path, dst: Path, results: dict) -> Path:
    """A results directory holding ``results`` and a copy of the run's action logs."""
    dst.mkdir(parents=True, exist_ok=True)
    if (run_dir / "actions").exists() and not (dst / "actions").exists():
        shutil.copytree(run_dir / "actions", dst / "actions")
    (dst / "results.json").write_text(json.dumps(results, indent=1))
    return dst


def recompute_aggregate(results: dict) -> dict:
    """The results with the aggregate made consistent with (possibly edited) per_episode records."""
    results["per_episode"] = sort_records(results["per_episode"])
    results["aggregate"] = aggregate(results["per_episode"])
    return results


def sub_grid(results: dict, conditions, trials: int) -> dict:
    """A consistent results file for a sub-grid of the run (as if evaluated on that grid only)."""
    out = copy.deepcopy(results)
    out["protocol"]["conditions"] = list(conditions)
    out["protocol"]["trials"] = trials
    out["per_episode"] = [r for r in out["per_episode"] if r["condition"] in conditions and r["trial"] < trials]
    return recompute_aggregate(out)


def renamed(results: dict, name: str) -> dict:
    """Same episodes under another policy name: different content, so not a duplicate."""
    out = copy.deepcopy(results)
    out["policy"]["name"] = name
    return out


# ---------------------------------------------------------------------------- PostgreSQL
def postgres_bin_dir() -> Path | None:
    if shutil.which("pg_ctl") and shutil.which("initdb"):
        return Path(shutil.which("pg_ctl")).resolve().parent
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"))
    return Path(found[-1]).parent if found else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def postgres_server():
    """Yields (admin URL, None) of a fresh server on a loopback port, or (None, reason to skip)."""
    try:
        import psycopg  # noqa: F401
    except ImportError:
        yield None, "psycopg is not installed (pip install -e '.[db]')"
        return
    bin_dir = postgres_bin_dir()
    if bin_dir is None:
        yield None, "no PostgreSQL server binaries (pg_ctl, initdb); apt-get install postgresql to test on it"
        return
    # initdb refuses to run as root: run the server as the 'postgres' account when we are root.
    run_as = {}
    root = Path(tempfile.mkdtemp(prefix="slim-lb-pg-"))
    if os.geteuid() == 0:
        try:
            pw = pwd.getpwnam("postgres")
        except KeyError:
            yield None, "running as root and there is no 'postgres' account to run the server as"
            return
        run_as = {"user": pw.pw_uid, "group": pw.pw_gid, "extra_groups": []}
        os.chown(root, pw.pw_uid, pw.pw_gid)
    data, port = root / "data", _free_port()
    try:
        subprocess.run([str(bin_dir / "initdb"), "-D", str(data), "-U", "postgres", "-A", "trust", "-E", "UTF8",
                        "--no-sync"], check=True, capture_output=True, timeout=120, cwd=root, **run_as)
        subprocess.run([str(bin_dir / "pg_ctl"), "-D", str(data), "-l", str(root / "log"), "-w", "-t", "60", "-o",
                        f"-p {port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off", "start"],
                       check=True, capture_output=True, timeout=120, cwd=root, **run_as)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as exc:
        detail = getattr(exc, "stderr", b"") or b""
        shutil.rmtree(root, ignore_errors=True)
        yield None, f"could not start a PostgreSQL server: {exc} {detail.decode(errors='replace')[-300:]}"
        return
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/postgres", None
    finally:
        subprocess.run([str(bin_dir / "pg_ctl"), "-D", str(data), "-m", "immediate", "-w", "stop"],
                       capture_output=True, timeout=60, cwd=root, **run_as)
        shutil.rmtree(root, ignore_errors=True)


def new_postgres_database(admin_url: str, name: str) -> str:
    """A fresh, empty database on the test server; returns its URL."""
    import sqlalchemy as sa
    engine = sa.create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}"'))
        conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
    engine.dispose()
    return admin_url.rsplit("/", 1)[0] + "/" + name


# ---------------------------------------------------------------------------- Chromium
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync")


def find_or_install_chromium() -> tuple[str | None, str | None]:
    """(path to chromium, None), installing Debian's package when missing and we are root; else
    (None, why not)."""
    for name in ("chromium", "chromium-browser"):
        if shutil.which(name):
            return shutil.which(name), None
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        return None, "chromium is not installed and cannot be installed here (needs root and apt-get)"
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    install = ["apt-get", "install", "-y", "--no-install-recommends", "chromium"]
    try:
        if subprocess.run(install, capture_output=True, env=env, timeout=900).returncode != 0:
            subprocess.run(["apt-get", "update"], capture_output=True, env=env, timeout=600, check=True)
            subprocess.run(install, capture_output=True, env=env, timeout=900, check=True)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as exc:
        return None, f"chromium could not be installed with apt-get: {exc}"
    path = shutil.which("chromium")
    return (path, None) if path else (None, "apt-get installed chromium but it is not on PATH")


def chromium(binary: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run headless Chromium with a fresh profile (never the user's; no network services)."""
    with tempfile.TemporaryDirectory(prefix="slim-lb-chromium-") as profile:
        return subprocess.run([binary, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args],
                              capture_output=True, text=True, timeout=timeout)


# ---------------------------------------------------------------------------- synthetic entries
def synthetic_entry(entry_id: int, name: str, score_fn, grid=None, **fields):
    """A board Entry with ``score_fn(task, condition, trial)`` scores on ``grid`` (default: the protocol),
    verified by default (the board ranks only replayed entries; pass ``verified=None`` for one never
    replayed, ``False`` for a failed replay)."""
    from slim_envs.leaderboard.grid import protocol_grid
    from slim_envs.leaderboard.storage import Entry
    grid = grid or protocol_grid()
    base = dict(id=entry_id, name=name, notes="", policy_spec=name, uses_privileged=False, partial=False,
                assets_match=True, deviations=[], grid=grid, model_size_m=None, latency_ms=None,
                submitted_at="2026-01-01T00:00:00+00:00", has_action_logs=True, package_sha256="0" * 64,
                assets_sha256="0" * 64, mujoco_version="4.0.1", errored=0, verified=True,
                scores={k: float(score_fn(*k)) for k in grid.keys()})
    base.update(fields)
    return Entry(**base)
