"""msgpack with numpy arrays, in openpi's wire format, and never pickle.

Format (the one openpi's ``openpi_client.msgpack_numpy`` reads and writes, so either side can be openpi):

- ``np.ndarray``  -> map ``{b"__ndarray__": True, b"data": <raw bytes, C order>, b"dtype": dtype.str, b"shape": [...]}``
- ``np.generic``  -> map ``{b"__npgeneric__": True, b"data": scalar.item(), b"dtype": dtype.str}``

The marker keys are msgpack *bin* (bytes), the dtype is its ``.str`` (``"<f4"``, ``"|u1"``...), the data is
the array's bytes in C order. numpy scalars that subclass a Python type (``np.float64``, ``np.str_``) are
packed by msgpack as that type before the hook runs, exactly as on openpi's side.

Object and structured ("void") dtypes are refused in both directions: they can only travel via pickle, and
an object dtype read from a peer's bytes would turn attacker-chosen bytes into pointers.
"""
from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np

NDARRAY_KEY = b"__ndarray__"
NPGENERIC_KEY = b"__npgeneric__"
_REFUSED_KINDS = {"O": "object", "V": "structured/void"}


def _checked_dtype(dtype: Any) -> np.dtype:
    dtype = np.dtype(dtype)
    if dtype.kind in _REFUSED_KINDS:
        raise TypeError(f"numpy dtype {dtype} ({_REFUSED_KINDS[dtype.kind]}) cannot be sent without pickle")
    return dtype


def _encode(obj: Any) -> Any:
    """msgpack ``default`` hook: called for every object msgpack cannot pack itself."""
    if isinstance(obj, np.ndarray):
        dtype = _checked_dtype(obj.dtype)
        # tobytes() is C order even for views/Fortran arrays, matching the shape we send.
        return {NDARRAY_KEY: True, b"data": obj.tobytes(), b"dtype": dtype.str, b"shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        dtype = _checked_dtype(obj.dtype)
        return {NPGENERIC_KEY: True, b"data": obj.item(), b"dtype": dtype.str}
    raise TypeError(f"cannot pack {type(obj).__name__} for the policy wire (use numbers, str, bytes, lists, "
                    f"dicts and numpy arrays)")


def _decode(obj: dict) -> Any:
    """msgpack ``object_hook``: turns the marker maps back into numpy objects; other maps pass through."""
    if NDARRAY_KEY in obj:
        dtype = _checked_dtype(obj[b"dtype"])
        shape = tuple(int(n) for n in obj[b"shape"])
        data = obj[b"data"]
        expected = math.prod(shape) * dtype.itemsize
        if len(data) != expected:
            raise ValueError(f"ndarray of shape {shape} and dtype {dtype} needs {expected} bytes, got {len(data)}")
        # copy(): the buffer is an immutable bytes object; policies may want to write into their inputs.
        return np.ndarray(shape=shape, dtype=dtype, buffer=data).copy()
    if NPGENERIC_KEY in obj:
        return _checked_dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def packb(obj: Any) -> bytes:
    """Serialise ``obj`` (nested dicts/lists of numbers, strings, numpy arrays) to msgpack bytes."""
    return msgpack.packb(obj, default=_encode, use_bin_type=True)


def unpackb(data: bytes) -> Any:
    """Inverse of :func:`packb`; also reads what openpi's packer writes."""
    return msgpack.unpackb(data, object_hook=_decode, raw=False)
