"""The package installs like one: an sdist built from the checkout's files, a wheel built from that sdist,
installed into a fresh virtualenv in a temporary directory far from the checkout, runs there (the list, an
expert episode of every task under nominal and distractor, a one-trial eval, submit and show on the board
seeded from the references inside the package) without the learning stack.

Slow (minutes: most of it is pip installing the pinned base dependencies). Dependencies come from a wheel
cache, ``$SLIM_WHEEL_CACHE`` (default ``~/.cache/slim-bench/wheels``), filled from the package index on the
first run; later runs install from it alone (``--no-index``). torch is not among them: the base install
must not pull it.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HELPER = REPO / "tests" / "helpers" / "installed_episodes.py"
WHEEL_CACHE = Path(os.environ.get("SLIM_WHEEL_CACHE") or Path.home() / ".cache" / "slim-bench" / "wheels")
BUILD = "from setuptools import build_meta as b; import sys; print(b.build_{kind}(sys.argv[1]))"


def run(args, **kwargs) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(a) for a in args], capture_output=True, text=True, **kwargs)
    assert proc.returncode == 0, f"{' '.join(map(str, args))} exited {proc.returncode}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def copy_checkout(dest: Path) -> None:
    """The checkout's files as git sees them (committed or not, never ignored ones): what a clone builds from."""
    listed = run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO).stdout
    for rel in filter(None, listed.split("\0")):
        src = REPO / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def build(kind: str, source: Path, out: Path) -> Path:
    """An sdist or a wheel by setuptools' PEP 517 hooks (this interpreter's setuptools: no download)."""
    name = run([sys.executable, "-c", BUILD.format(kind=kind), out], cwd=source).stdout.split()[-1]
    return out / name


def pip(venv_python: Path, *args) -> subprocess.CompletedProcess:
    return run([sys.executable, "-m", "pip", "--python", venv_python, "--disable-pip-version-check", *args])


@pytest.mark.slow
def test_the_wheel_installs_and_runs_far_from_the_checkout(tmp_path):
    src, dist = tmp_path / "src", tmp_path / "dist"
    dist.mkdir()
    copy_checkout(src)
    sdist = build("sdist", src, dist)
    with tarfile.open(sdist) as tar:
        tar.extractall(tmp_path / "unpacked", filter="data")
    wheel = build("wheel", tmp_path / "unpacked" / sdist.name.removesuffix(".tar.gz"), dist)

    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", venv])
    python = venv / "bin" / "python"
    WHEEL_CACHE.mkdir(parents=True, exist_ok=True)
    install = ["install", "--no-compile", "--no-index", "--find-links", WHEEL_CACHE, wheel]
    try:
        pip(python, *install)
    except AssertionError:   # a cold cache: fill it from the index, then install from it alone
        pip(python, "download", "--dest", WHEEL_CACHE, wheel)
        pip(python, *install)
    names = {p["name"].lower() for p in json.loads(pip(python, "list", "--format=json").stdout)}
    assert "slim-bench" in names and not names & {"torch", "ray", "transformers", "pyarrow", "sentence-transformers"}

    work = tmp_path / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SLIM_ASSETS_DIR", "SLIM_REFERENCES_DIR",
                                                             "SLIM_LEADERBOARD_DB")}
    env.update(HOME=str(tmp_path / "home"), XDG_DATA_HOME=str(tmp_path / "data"), MUJOCO_GL=env.get("MUJOCO_GL", "egl"))
    bin_dir = venv / "bin"

    def cli(*args) -> str:
        return run([bin_dir / "slim-envs", *args], cwd=work, env=env).stdout

    assert "carrot_in_bowl" in cli("list") and "distractor" in cli("list")
    report = json.loads(run([python, HELPER, REPO], cwd=work, env=env).stdout.splitlines()[-1])
    assert set(report["scores"].values()) == {1.0} and len(report["scores"]) == 10, report["scores"]
    assert report["imported"] == []
    assert "needs the [policy] extra" in report["policy_message"]

    cli("eval", "--policy", "expert", "--tasks", "carrot_in_bowl", "--conditions", "nominal", "--trials", "1",
        "--record-actions", "--out", "runs/e", "--quiet")
    results = json.loads((work / "runs" / "e" / "results.json").read_text())
    assert results["aggregate"]["overall"] == 100.0
    assert "stored entry" in cli("leaderboard", "submit", "runs/e/results.json", "--allow-partial", "--name", "installed")
    board = cli("leaderboard", "show")
    # The board was seeded from the references inside the package, and lives in the user's data directory.
    assert "installed" in board and "slim-cpu-kp-swa" in board and "expert-extended" in board
    assert (tmp_path / "data" / "slim-bench" / "leaderboard.sqlite").is_file()

    slim = subprocess.run([bin_dir / "slim-envs", "eval", "--policy", "slim:nothing", "--tasks", "carrot_in_bowl",
                           "--conditions", "nominal", "--trials", "1", "--out", "runs/s", "--quiet"],
                          cwd=work, env=env, capture_output=True, text=True)
    assert slim.returncode == 2 and "needs the [policy] extra" in slim.stderr, slim.stderr
