"""Image codecs of the demo files: JPEG frames are standard files close to the original; gzip is exact;
malformed views are named clearly."""
from __future__ import annotations

import io

import h5py
import numpy as np
import pytest
from PIL import Image

from slim_envs.demos.frames import FrameReader, decode_jpeg, encode_jpeg, write_frames


def _frames(n=4, size=32) -> np.ndarray:
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:size, 0:size]
    base = np.stack([xx * 255 // size, yy * 255 // size, (xx + yy) * 127 // size], -1).astype(np.uint8)
    return np.stack([np.clip(base.astype(int) + rng.integers(-8, 9, base.shape), 0, 255).astype(np.uint8)
                     for _ in range(n)])


def test_jpeg_frames_are_standard_rgb_files_close_to_the_original(tmp_path):
    frames = _frames()
    with h5py.File(tmp_path / "f.hdf5", "w") as f:
        g = f.create_group("demo")
        g.attrs["image_codec"] = "jpeg"
        write_frames(g, "obs/workspace_rgb", frames, "jpeg")
        reader = FrameReader.of(g, "workspace_rgb")
        assert reader.shape == frames.shape and len(reader) == len(frames)
        decoded = reader.read_all()
        assert decoded.dtype == np.uint8 and decoded.shape == frames.shape
        assert np.abs(decoded.astype(int) - frames).mean() < 4.0
        pil = np.asarray(Image.open(io.BytesIO(reader.raw(2).tobytes())).convert("RGB"))   # another decoder
        assert np.abs(pil.astype(int) - frames[2]).mean() < 4.0   # channels are RGB, not OpenCV's BGR
        assert reader.matches(1, frames[1]) and not reader.matches(1, frames[0])


def test_gzip_frames_are_exact(tmp_path):
    frames = _frames()
    with h5py.File(tmp_path / "f.hdf5", "w") as f:
        g = f.create_group("demo")   # no image_codec attribute: files from before the codecs are gzip
        write_frames(g, "obs/wrist_rgb", frames, "gzip")
        reader = FrameReader.of(g, "wrist_rgb")
        assert reader.codec == "gzip" and np.array_equal(reader.read_all(), frames) and np.array_equal(reader[3], frames[3])


def test_bad_input_gets_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="unknown image codec 'png'"):
        write_frames(h5py.File(tmp_path / "a.hdf5", "w"), "x", _frames(), "png")
    with pytest.raises(ValueError, match="not a decodable JPEG image"):
        decode_jpeg(np.frombuffer(b"definitely not a jpeg", np.uint8))
    with pytest.raises(ValueError, match=r"decoded frame has shape \(32, 32, 3\), expected \(64, 64, 3\)"):
        decode_jpeg(encode_jpeg(_frames(1)[0]), (64, 64, 3))
    with h5py.File(tmp_path / "b.hdf5", "w") as f:
        f.create_dataset("obs/v", data=_frames())
        with pytest.raises(ValueError, match=r"a jpeg view is a \(T,\) dataset of uint8 byte arrays"):
            FrameReader(f["obs/v"], "jpeg")
