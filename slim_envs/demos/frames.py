"""How demo images are stored: one codec per demo, and one reader every consumer uses.

Two codecs (the demo attribute ``image_codec`` names it; files without the attribute are ``gzip``):

``jpeg`` (the default)  ``obs/<view>`` is a (T,) dataset of variable-length uint8 arrays, each a
                        standard JPEG file of the (S, S, 3) RGB frame (quality ``JPEG_QUALITY``, 4:4:4, so
                        colours are not subsampled). Any JPEG decoder reads a frame; channels are RGB.
``gzip`` (lossless)     ``obs/<view>`` is a (T, S, S, 3) uint8 dataset, one frame per chunk, gzip level 4.

Why JPEG by default: 150 demos x 5 tasks at 224 px are ~150k steps x 2 views. Measured on a 141-step
carrot_in_bowl demo (224 px, per frame): gzip-4 55-59 KB, PNG-6 43 KB, WebP lossless 31-33 KB (55 ms to
encode), JPEG q95 4:4:4 19.7 KB, q93 16.3 KB, q90 13.8 KB (PSNR 40.5 dB, mean |error| ~1.5/255, 0.2 ms
to encode and 0.4 ms to decode, 6x faster to read than gzip). Only JPEG fits the 6 GB budget; q90 leaves
a margin. Nothing is lost for good: ``states`` hold the raw MuJoCo state of every step, so
``slim-envs demos rerender --image-codec gzip`` reproduces the exact lossless frames, and
``demos verify --images`` checks a JPEG demo by re-encoding a fresh render (libjpeg is deterministic, so
the bytes must match).
"""
from __future__ import annotations

import cv2
import h5py
import numpy as np

from slim_envs.demos.layout import CODECS, GZIP, JPEG_QUALITY, JPEG_SAMPLING_444

_BYTES = h5py.vlen_dtype(np.dtype(np.uint8))


def check_codec(codec: str) -> str:
    if codec not in CODECS:
        raise ValueError(f"unknown image codec {codec!r}; choose one of {', '.join(CODECS)}")
    return codec


def codec_from_attrs(attrs) -> str:
    """The ``image_codec`` of a demo's attributes; demos written before the attribute existed are gzip."""
    codec = attrs.get("image_codec", "gzip")
    return codec.decode() if isinstance(codec, bytes) else str(codec)


def codec_of(group: h5py.Group) -> str:
    return codec_from_attrs(group.attrs)


def encode_jpeg(frame: np.ndarray) -> np.ndarray:
    """(S, S, 3) uint8 RGB -> the bytes of a JPEG file, as a uint8 array."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, JPEG_SAMPLING_444])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.reshape(-1)


def decode_jpeg(data: np.ndarray, shape: tuple[int, ...] | None = None) -> np.ndarray:
    image = cv2.imdecode(np.asarray(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError("not a decodable JPEG image (corrupted frame)")
    if shape is not None and image.shape != tuple(shape):
        raise ValueError(f"decoded frame has shape {image.shape}, expected {tuple(shape)}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def write_frames(group: h5py.Group, path: str, frames: np.ndarray, codec: str) -> None:
    """Store (T, S, S, 3) uint8 ``frames`` as ``group[path]`` with ``codec``."""
    frames = np.ascontiguousarray(frames, np.uint8)
    if check_codec(codec) == "gzip":
        group.create_dataset(path, data=frames, chunks=(1,) + frames.shape[1:], **GZIP)
        return
    ds = group.create_dataset(path, shape=(len(frames),), dtype=_BYTES)
    for t, frame in enumerate(frames):
        ds[t] = encode_jpeg(frame)
    ds.attrs["frame_shape"] = np.asarray(frames.shape[1:], np.int64)
    ds.attrs["jpeg_quality"] = JPEG_QUALITY


class FrameReader:
    """Frames of one stored view, decoded on access: ``reader[t]`` -> (S, S, 3) uint8, row 0 the top."""

    def __init__(self, ds: h5py.Dataset, codec: str):
        self.ds, self.codec = ds, check_codec(codec)
        if codec == "jpeg":
            if ds.ndim != 1 or ds.dtype != _BYTES:
                raise ValueError(f"{ds.name}: a jpeg view is a (T,) dataset of uint8 byte arrays, found shape "
                                 f"{ds.shape} dtype {ds.dtype}")
            self.frame_shape = tuple(int(x) for x in ds.attrs.get("frame_shape", ()))
        else:
            self.frame_shape = tuple(ds.shape[1:])

    @classmethod
    def of(cls, group: h5py.Group, view: str) -> "FrameReader":
        return cls(group[f"obs/{view}"], codec_of(group))

    def __len__(self) -> int:
        return int(self.ds.shape[0])

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self),) + self.frame_shape

    def __getitem__(self, t: int) -> np.ndarray:
        if self.codec == "gzip":
            return self.ds[t]
        return decode_jpeg(self.ds[t], self.frame_shape)

    def raw(self, t: int) -> np.ndarray:
        """The stored bytes (jpeg) or array (gzip) of frame t, undecoded."""
        return self.ds[t]

    def read_all(self) -> np.ndarray:
        if self.codec == "gzip":
            return self.ds[()]
        return np.stack([decode_jpeg(x, self.frame_shape) for x in self.ds[()]]) if len(self) else \
            np.zeros((0,) + self.frame_shape, np.uint8)

    def matches(self, t: int, frame: np.ndarray) -> bool:
        """Whether stored frame t is exactly what this codec makes of ``frame`` (a fresh render)."""
        if self.codec == "gzip":
            return bool(np.array_equal(self.ds[t], frame))
        return bool(np.array_equal(self.ds[t], encode_jpeg(frame)))
