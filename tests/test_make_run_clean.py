"""`make run` leaves `git status` clean: every path it writes (the eval's OUT, the board database and the
rendered board) is git-ignored, and the committed board is rendered only on purpose (`make board`).

Read from `make -n run` (the commands, not run) and the code's default paths: the run itself takes minutes."""
from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
OUT_FILES = ("results.json", "results.md", "episodes.jsonl", "run.json", "progress.png", "conditions_trial0.png",
             "actions/carrot_in_bowl/nominal/0.npy", "videos/x.mp4")
BOARD_FILES = ("index.html", "leaderboard.md", "leaderboard.png")

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("git") is None
                                or not (REPO / ".git").exists(), reason="needs make, git and a git checkout")


def _commands(*make_args: str) -> list[list[str]]:
    """The slim-envs command lines `make -n run` would execute."""
    text = subprocess.run(["make", "-n", "run", *make_args], cwd=REPO, capture_output=True, text=True,
                          check=True).stdout
    return [shlex.split(line)[1:] for line in text.splitlines() if line.split()[:1]
            and line.split()[0].endswith("/slim-envs")]


def _option(args: list[str], name: str):
    return args[args.index(name) + 1] if name in args else None


def _written_paths(commands) -> list[str]:
    from slim_envs.leaderboard import db, render
    paths = []
    for args in commands:
        if args[0] == "eval":
            paths += [f"{_option(args, '--out')}/{f}" for f in OUT_FILES]
        elif args[:2] == ["leaderboard", "render"]:
            out = _option(args, "--out") or str(render.DEFAULT_DIR.relative_to(REPO))
            paths += [f"{out}/{f}" for f in BOARD_FILES]
        elif args[0] == "leaderboard" and _option(args, "--db") is None:
            sqlite = Path(db.default_url().removeprefix("sqlite:///")).relative_to(REPO)
            paths += [f"{sqlite}{suffix}" for suffix in ("", "-wal", "-shm", "-journal")]
    return paths


def _not_ignored(paths) -> list[str]:
    """Paths git would report (tracked, or untracked and not ignored)."""
    tracked = subprocess.run(["git", "ls-files", "--", *paths], cwd=REPO, capture_output=True, text=True,
                             check=True).stdout.split()
    ignored = subprocess.run(["git", "check-ignore", "--", *paths], cwd=REPO, capture_output=True,
                             text=True).stdout.split()
    return sorted(set(tracked) | (set(paths) - set(ignored)))


@pytest.mark.parametrize("make_args", [(), ("POLICY=random", "TRIALS=2"), ("POLICY=slim:runs/slim_s2",),
                                       ("POLICY=ws://127.0.0.1:8000",)])
def test_everything_make_run_writes_is_ignored(make_args, monkeypatch):
    monkeypatch.delenv("SLIM_LEADERBOARD_DB", raising=False)
    commands = _commands(*make_args)
    assert [a[:2] for a in commands] == [["eval", "--policy"], ["leaderboard", "submit"], ["leaderboard", "show"],
                                         ["leaderboard", "render"]]
    paths = _written_paths(commands)
    assert len(paths) > len(OUT_FILES) + len(BOARD_FILES)
    assert _not_ignored(paths) == []


def test_render_defaults_to_an_ignored_folder_and_the_committed_board_is_tracked():
    from slim_envs.leaderboard import render
    default = [str((render.DEFAULT_DIR / f).relative_to(REPO)) for f in BOARD_FILES]
    assert _not_ignored(default) == []
    committed = [str((render.COMMITTED_DIR / f).relative_to(REPO)) for f in BOARD_FILES]
    assert _not_ignored(committed) == committed   # tracked: regenerated only with --out leaderboard (make board)
    text = subprocess.run(["make", "-n", "board"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    assert "leaderboard render --out leaderboard" in text
