"""Scratch virtualenvs with lerobot and robomimic, for the slow tests that read our exports with the
readers' own code. Neither package is a dependency of slim-bench; the venvs live outside the repository
($SLIM_LEROBOT_VENV, default /tmp/lerobot-venv; $SLIM_ROBOMIMIC_VENV, default /tmp/robomimic-venv) and
are built on first use (minutes), then reused.

Why these pins (seen on this machine, Python 3.11, x86_64):
- lerobot 0.4.4 asks for torch < 2.11 and torchcodec < 0.11, but the torch builds on this machine's disk
  are 2.13.0 (CPU) and 2.14.1 (with torchvision 0.29.1), both for Python 3.11; PyPI's torch is a
  multi-GB CUDA download, and PyPI's torchvision fails to import beside the 2.13.0 CPU build. So
  lerobot goes in with --no-deps on torch 2.14.1 + torchvision 0.29.1 + torchcodec 0.14.0 (the release
  built for torch 2.14), with the rest of its run-time dependencies listed below. Python 3.11 rather
  than 3.12 because those wheels are cp311 (lerobot itself needs >= 3.10).
- torchvision 0.29 has no video reader, so lerobot decodes with torchcodec, which loads the system's
  FFmpeg libraries (Debian: libavcodec59 libavformat59 libavutil57 libswscale6 libswresample4 libavdevice59
  libavfilter8).
- robomimic 0.3.0 goes in with --no-deps (its egl_probe dependency builds from source with cmake); the
  dataset code needs only torch (2.13.0 from disk), h5py, numpy, psutil, tqdm and termcolor.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

LEROBOT_VENV = Path(os.environ.get("SLIM_LEROBOT_VENV", "/tmp/lerobot-venv"))
ROBOMIMIC_VENV = Path(os.environ.get("SLIM_ROBOMIMIC_VENV", "/tmp/robomimic-venv"))
LEROBOT_STEPS = (
    ("torch==2.14.1", "torchvision==0.29.1"),
    ("--no-deps", "lerobot==0.4.4", "torchcodec==0.14.0"),
    ("datasets>=4,<5", "huggingface-hub>=0.34.2,<0.36", "av>=15,<16", "accelerate>=1.10,<2", "jsonlines",
     "packaging<26", "einops", "deepdiff", "termcolor", "imageio[ffmpeg]", "draccus==0.10.0",
     "opencv-python-headless<4.13", "gymnasium>=1.1.1,<2", "pandas"),
)
LEROBOT_CHECK = "import torchcodec.decoders, lerobot.datasets.lerobot_dataset"
ROBOMIMIC_STEPS = (
    ("torch==2.13.0", "h5py", "numpy", "psutil", "tqdm", "termcolor"),
    ("--no-deps", "robomimic==0.3.0"),
)
ROBOMIMIC_CHECK = "import robomimic.utils.dataset"
FFMPEG_LIBS = "libavcodec59 libavformat59 libavutil57 libswscale6 libswresample4 libavdevice59 libavfilter8"


def _run(cmd, timeout=1800) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def _missing_ffmpeg(stderr: str) -> bool:
    return "torchcodec" in stderr and "libav" in stderr


def ensure(venv: Path, steps, check: str) -> tuple[str | None, str]:
    """(python of the venv, a note): the venv is (re)built when its check import fails for another reason
    than missing system libraries. (None, why) when it cannot be built or imported here."""
    python = venv / "bin" / "python"
    ffmpeg_hint = f"torchcodec needs FFmpeg's shared libraries: apt-get install {FFMPEG_LIBS}"
    if python.exists():
        res = _run([str(python), "-c", check])
        if res.returncode == 0:
            return str(python), f"reused {venv}"
        if _missing_ffmpeg(res.stderr):
            return None, ffmpeg_hint
    start = time.monotonic()
    made = _run([sys.executable, "-m", "venv", "--clear", str(venv)])
    if made.returncode:
        return None, f"cannot create {venv}: {made.stderr[-500:]}"
    for step in steps:
        res = _run(["nice", "-n", "19", str(python), "-m", "pip", "install", "-q", *step])
        if res.returncode:
            return None, f"pip install {' '.join(step)} failed in {venv}: {res.stderr[-1500:]}"
    imported = _run([str(python), "-c", check])
    if imported.returncode:
        if _missing_ffmpeg(imported.stderr):
            return None, ffmpeg_hint
        return None, f"{check!r} fails in {venv}: {imported.stderr[-800:]}"
    return str(python), f"built {venv} in {time.monotonic() - start:.0f} s"


def version(python: str, package: str) -> str:
    res = _run([python, "-c", f"import importlib.metadata as m; print(m.version({package!r}))"])
    return res.stdout.strip()


def run_reader(python: str, script: Path, *args: str, home: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    """``script`` in the venv, offline, with its Hugging Face caches under ``home``."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1",
           "HF_HOME": str(home), "PYTHONPATH": ""}
    return subprocess.run(["nice", "-n", "19", python, str(script), *args], capture_output=True, text=True,
                          timeout=timeout, env=env)
