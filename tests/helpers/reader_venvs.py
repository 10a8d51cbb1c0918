"""Scratch virtualenvs with lerobot and robomimic, for the slow tests that read our exports with the
readers' own code. Neither package is a dependency of slim-bench; the venvs live outside the repository
and are built on first use (minutes), then reused.

- lerobot: the one virtualenv that reads, trains and serves, slim_envs/policies/lerobot/venv.py (its recipe and why
  each pin; $SLIM_LEROBOT_VENV, default ~/.cache/slim-bench/lerobot-venv).
- robomimic ($SLIM_ROBOMIMIC_VENV, default /tmp/robomimic-venv): robomimic 0.3.0 goes in with --no-deps
  (its egl_probe dependency builds from source with cmake); the dataset code needs only torch (2.13.0
  from disk), h5py, numpy, psutil, tqdm and termcolor.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from slim_envs.policies.lerobot import venv as lerobot_venv

LEROBOT_VENV = lerobot_venv.venv_path()
ROBOMIMIC_VENV = Path(os.environ.get("SLIM_ROBOMIMIC_VENV", "/tmp/robomimic-venv"))
LEROBOT_STEPS = lerobot_venv.STEPS
LEROBOT_CHECK = lerobot_venv.CHECK
ROBOMIMIC_STEPS = (
    ("torch==2.13.0", "h5py", "numpy", "psutil", "tqdm", "termcolor"),
    ("--no-deps", "robomimic==0.3.0"),
)
ROBOMIMIC_CHECK = "import robomimic.utils.dataset"
FFMPEG_LIBS = lerobot_venv.FFMPEG_LIBS


def _run(cmd, timeout=1800) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def ensure(venv: Path, steps, check: str) -> tuple[str | None, str]:
    """(python of the venv, a note), built by the LeRobot recipe's own builder (``slim_envs.policies.lerobot.venv``)
    from this interpreter: the same rebuild rule and messages for both reader venvs."""
    return lerobot_venv.ensure(venv, steps, check, base_python=sys.executable)


def version(python: str, package: str) -> str:
    res = _run([python, "-c", f"import importlib.metadata as m; print(m.version({package!r}))"])
    return res.stdout.strip()


def run_reader(python: str, script: Path, *args: str, home: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    """``script`` in the venv, offline, with its Hugging Face caches under ``home``."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1",
           "HF_HOME": str(home), "PYTHONPATH": ""}
    return subprocess.run(["nice", "-n", "19", python, str(script), *args], capture_output=True, text=True,
                          timeout=timeout, env=env)
