"""MP4 files at a constant frame rate, written with the ffmpeg that imageio-ffmpeg ships in its wheel.

Encoding (what the LeRobot export's ``info.json`` records per video feature):
  H.264 (libx264), yuv444p, CRF 18, a keyframe every 2 frames (GOP 2) and no B-frames, so a reader that
  seeks to any frame decodes at most one other frame (LeRobot's own default GOP is 2 for the same reason);
  frame i has presentation time i / fps exactly. H.264 rather than LeRobot's default AV1 because every
  decoder library (torchcodec, PyAV, OpenCV, ffmpeg) reads it. Full-resolution chroma (4:4:4) because
  4:2:0 is what loses most: on a 224-px demo of JPEG-stored frames, PSNR against the stored frames was
  35-36 dB with yuv420p at any CRF and 39-40 dB with yuv444p at CRF 18 (about the JPEG's own 40.5 dB), at
  the same ~4 KB per frame and ~3 ms per frame to encode. Browsers do not play 4:4:4 H.264; ffplay and
  VLC do.
Frames go in as RGB uint8, row 0 the top of the picture, and come out the same way up.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import imageio_ffmpeg

CODEC = "h264"
ENCODER = "libx264"
PIX_FMT = "yuv444p"
CRF = 18            # visually lossless for these renders; measured in the tests as PSNR against the source
GOP = 2


def encoding_info(height: int, width: int, fps: int) -> dict:
    """LeRobot's per-video ``info`` block (the keys its ``get_video_info`` writes)."""
    return {"video.height": height, "video.width": width, "video.codec": CODEC, "video.pix_fmt": PIX_FMT,
            "video.is_depth_map": False, "video.fps": fps, "video.channels": 3, "has_audio": False}


def ffmpeg_exe() -> str:
    return imageio_ffmpeg.get_ffmpeg_exe()


class Mp4Writer:
    """Append (T, H, W, 3) uint8 frames to one MP4; ``frames`` counts what was written."""

    def __init__(self, path: Path, height: int, width: int, fps: int):
        if PIX_FMT == "yuv420p" and (height % 2 or width % 2):
            raise ValueError(f"yuv420p needs even frame sizes, got {width}x{height}")
        self.path, self.shape, self.frames = Path(path), (height, width, 3), 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._gen = imageio_ffmpeg.write_frames(
            str(self.path), (width, height), fps=fps, codec=ENCODER, pix_fmt_in="rgb24", pix_fmt_out=PIX_FMT,
            quality=None, macro_block_size=1, ffmpeg_log_level="error",
            output_params=["-crf", str(CRF), "-g", str(GOP), "-bf", "0", "-movflags", "+faststart"])
        self._gen.send(None)

    def write(self, frames: np.ndarray) -> None:
        frames = np.ascontiguousarray(frames, np.uint8)
        if frames.shape[1:] != self.shape:
            raise ValueError(f"{self.path.name}: frames of shape {frames.shape[1:]}, expected {self.shape}")
        for frame in frames:
            self._gen.send(frame)
        self.frames += len(frames)

    def size_bytes(self) -> int:
        return self.path.stat().st_size if self.path.exists() else 0

    def close(self) -> None:
        if self._gen is not None:
            self._gen.close()
            self._gen = None


def read_mp4(path: Path) -> np.ndarray:
    """Every frame of an MP4 as (T, H, W, 3) uint8 RGB (for checks; decodes with the same ffmpeg)."""
    gen = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    meta = gen.__next__()
    width, height = meta["size"]
    frames = [np.frombuffer(buf, np.uint8).reshape(height, width, 3) for buf in gen]
    return np.stack(frames) if frames else np.zeros((0, height, width, 3), np.uint8)
