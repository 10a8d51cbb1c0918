"""The real command line in a subprocess: what a user typing `slim-envs ...` gets (exit code, output)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CELL = ["--tasks", "carrot_in_bowl", "--conditions", "nominal"]


def env() -> dict:
    out = dict(os.environ)
    out["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), out.get("PYTHONPATH")) if p)
    out.setdefault("MUJOCO_GL", "egl")
    return out


def run_cli(*args, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "slim_envs.cli", *map(str, args)], cwd=REPO, env=env(),
                          capture_output=True, text=True, timeout=timeout)


def popen_cli(*args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "slim_envs.cli", *map(str, args)], cwd=REPO, env=env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def eval_cli(policy: str, out: Path, *extra, trials: int = 1) -> subprocess.CompletedProcess:
    return run_cli("eval", "--policy", policy, *CELL, "--trials", trials, "--out", out, "--quiet", *extra)


def episodes(out: Path) -> list[dict]:
    path = Path(out) / "episodes.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
