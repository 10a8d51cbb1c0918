"""A small demonstration set for the training benchmarks (2 carrot_in_bowl demos, 64 px by default), made with
the real `slim-envs demos` command when a benchmark is not given --data."""
from __future__ import annotations

import contextlib
import io
from pathlib import Path


def small_demos(base: Path, image_size: int = 64) -> Path:
    from slim_envs.cli import main

    out = base / "demos"
    with contextlib.redirect_stdout(io.StringIO()):
        if main(["demos", "--tasks", "carrot_in_bowl", "--per-task", "2", "--image-size", str(image_size), "--out", str(out),
                 "--quiet"]):
            raise SystemExit("slim-envs demos failed")
    return out
