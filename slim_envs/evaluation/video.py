"""Per-episode mp4 videos: workspace and wrist views side by side, at the control rate."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from slim_envs.extras import require
from slim_envs.spec import CONTROL_HZ


def video_relpath(key) -> Path:
    return Path("videos") / key.task / key.condition / f"{key.trial:03d}.mp4"


class VideoWriter:
    """Collects frames from observations; ``close`` encodes them (H.264 via imageio-ffmpeg) atomically."""

    def __init__(self, path: Path):
        require("export", "eval --video", ("imageio_ffmpeg",))
        self.path = Path(path)
        self._frames: list[np.ndarray] = []

    def add(self, obs: dict) -> None:
        if "workspace_rgb" in obs:
            self._frames.append(np.concatenate([obs["workspace_rgb"], obs["wrist_rgb"]], axis=1))

    def close(self) -> bool:
        if not self._frames:
            return False
        import imageio.v2 as imageio   # local: imageio only for videos
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp.mp4")
        with imageio.get_writer(tmp, fps=CONTROL_HZ, codec="libx264", quality=7, macro_block_size=16,
                                ffmpeg_log_level="error") as writer:
            for frame in self._frames:
                writer.append_data(frame)
        os.replace(tmp, self.path)
        self._frames = []
        return True
