"""The LeRobot virtualenv that trains, serves and reads: ``python -m slim_envs.policies.lerobot.venv [PATH]`` builds it.

LeRobot is no dependency of slim-bench: it lives in its own virtualenv (``$SLIM_LEROBOT_VENV``, default
~/.cache/slim-bench/lerobot-venv), built from these pins with pip and Python 3.11 (``$SLIM_LEROBOT_BASE_PYTHON``,
default ``python3.11``), then reused. Stdlib only: it runs with any Python.

Why these pins (Python 3.11, x86_64, no GPU):
- lerobot 0.4.4 asks for torch < 2.11 and torchcodec < 0.11; the torch builds at hand here are 2.13.0+cpu
  and 2.14.1 (CUDA build), with torchvision 0.29.1. ACT needs torchvision (its ResNet backbone, frozen
  batch norm and the dataset's transforms), and PyPI's torchvision 0.28.0 (the one for torch 2.13) is a CUDA
  build whose compiled ops need libtorch_cuda.so, which the CPU torch lacks (``import torchvision``
  fails). So training needs torch 2.14.1 + torchvision 0.29.1, with its CUDA libraries (they are never
  loaded on a CPU-only machine, but the wheel requires them), and lerobot goes in with --no-deps beside
  torchcodec 0.14.0 (the release built for torch 2.14) and the rest of its run-time dependencies below.
- torchvision 0.29 has no video reader, so lerobot decodes with torchcodec, which loads the system's
  FFmpeg libraries (Debian: ``apt-get install`` FFMPEG_LIBS below).
- pyserial and diffusers: lerobot imports its motor-bus and groot code at start-up (training and policy
  loading fail without them); diffusers < 0.36 is lerobot 0.4.4's own bound.
- msgpack and websockets: the benchmark's policy server (slim_envs/policies/lerobot/server.py) runs in this venv.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

DEFAULT_VENV = Path.home() / ".cache" / "slim-bench" / "lerobot-venv"
LEROBOT_VERSION = "0.4.4"
STEPS = (
    ("torch==2.14.1", "torchvision==0.29.1"),
    ("--no-deps", f"lerobot=={LEROBOT_VERSION}", "torchcodec==0.14.0"),
    ("datasets>=4,<5", "huggingface-hub>=0.34.2,<0.36", "av>=15,<16", "accelerate>=1.10,<2", "jsonlines",
     "packaging<26", "einops", "deepdiff", "termcolor", "imageio[ffmpeg]", "draccus==0.10.0",
     "opencv-python-headless<4.13", "gymnasium>=1.1.1,<2", "pandas", "pyserial", "diffusers<0.36",
     "msgpack", "websockets>=13"),
)
# What must import for the venv to count as built: the dataset reader, ACT's policy code and the
# training entry point (each fails without one of the pins above).
CHECK = ("import torchcodec.decoders, lerobot.datasets.lerobot_dataset, lerobot.policies.act.modeling_act, "
         "lerobot.scripts.lerobot_train, msgpack, websockets.sync.server")
FFMPEG_LIBS = "libavcodec59 libavformat59 libavutil57 libswscale6 libswresample4 libavdevice59 libavfilter8"
# Training and serving never reach the Hugging Face hub (no pretrained weights, datasets given by --dataset.root).
OFFLINE_ENV = {"HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"}


def venv_path() -> Path:
    return Path(os.environ.get("SLIM_LEROBOT_VENV") or DEFAULT_VENV)


def venv_python() -> str:
    """The interpreter ``lerobot:`` specs use: ``$SLIM_LEROBOT_PYTHON``, else the venv's."""
    return os.environ.get("SLIM_LEROBOT_PYTHON") or str(venv_path() / "bin" / "python")


def _run(cmd, timeout=3600) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1", "PYTHONPATH": ""}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def _missing_ffmpeg(stderr: str) -> bool:
    return "torchcodec" in stderr and "libav" in stderr


def ensure(venv: Path, steps=STEPS, check: str = CHECK, base_python: str | None = None) -> tuple[str | None, str]:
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
    base = base_python or os.environ.get("SLIM_LEROBOT_BASE_PYTHON") or "python3.11"
    try:
        made = _run([base, "-m", "venv", "--clear", str(venv)])
    except FileNotFoundError:
        return None, f"no {base} to build {venv} with (LeRobot's torch wheels here are for Python 3.11)"
    if made.returncode:
        return None, f"cannot create {venv}: {made.stderr[-500:]}"
    for step in steps:
        res = _run([str(python), "-m", "pip", "install", "-q", *step])
        if res.returncode:
            return None, f"pip install {' '.join(step)} failed in {venv}: {res.stderr[-1500:]}"
    imported = _run([str(python), "-c", check])
    if imported.returncode:
        if _missing_ffmpeg(imported.stderr):
            return None, ffmpeg_hint
        return None, f"{check!r} fails in {venv}: {imported.stderr[-800:]}"
    return str(python), f"built {venv} in {time.monotonic() - start:.0f} s"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m slim_envs.policies.lerobot.venv", description=__doc__.split("\n\n")[0])
    parser.add_argument("path", nargs="?", type=Path, default=None,
                        help=f"where to build it (default $SLIM_LEROBOT_VENV or {DEFAULT_VENV})")
    args = parser.parse_args(argv)
    python, note = ensure(args.path or venv_path())
    print(note)
    if python is None:
        return 1
    print(f"LeRobot {LEROBOT_VERSION} interpreter: {python}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
