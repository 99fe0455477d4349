"""openpi's msgpack encoding of numpy values, with strict checks on what comes in.

An array is the map `{b"__ndarray__": True, b"data": C-order bytes, b"dtype": dtype.str,
b"shape": shape}`, a numpy scalar `{b"__npgeneric__": True, b"data": item, b"dtype": str}`
(openpi-client's `msgpack_numpy`). Decoding checks every array before touching its bytes: the
dtype must be plain numeric (no object, void or pickled types) and the byte count must match
the shape, so a frame cannot claim more memory than it carries. Nothing here uses pickle.
"""

from __future__ import annotations

import functools
from typing import Any

import msgpack
import numpy as np

ALLOWED_KINDS = frozenset("biuf")  # bool, signed/unsigned integers, floats
MAX_DIMS = 8


class WireError(ValueError):
    """A frame that is not valid msgpack-numpy, with what is wrong."""


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in ALLOWED_KINDS:
            raise WireError(f"cannot send an array of dtype {obj.dtype} (numeric only)")
        return {
            b"__ndarray__": True,
            b"data": np.ascontiguousarray(obj).data if obj.size else b"",
            b"dtype": obj.dtype.str,
            b"shape": list(obj.shape),
        }
    if isinstance(obj, np.generic):
        if obj.dtype.kind not in ALLOWED_KINDS:
            raise WireError(f"cannot send a scalar of dtype {obj.dtype} (numeric only)")
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    if isinstance(obj, tuple):
        return list(obj)
    raise WireError(f"cannot encode {type(obj).__name__}")


def _dtype(raw: Any) -> np.dtype:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    if not isinstance(raw, str):
        raise WireError(f"array dtype must be a string, got {type(raw).__name__}")
    return _checked_dtype(raw)


@functools.lru_cache(maxsize=64)
def _checked_dtype(raw: str) -> np.dtype:
    try:
        dtype = np.dtype(raw)
    except TypeError as exc:
        raise WireError(f"unknown array dtype {raw!r}") from exc
    if dtype.kind not in ALLOWED_KINDS or dtype.fields is not None or dtype.subdtype is not None:
        raise WireError(f"array dtype {raw!r} is not a plain numeric type")
    return dtype


def _object_hook(obj: dict) -> Any:
    if b"__ndarray__" in obj:
        dtype = _dtype(obj.get(b"dtype"))
        shape = obj.get(b"shape")
        data = obj.get(b"data")
        if not isinstance(shape, list | tuple) or len(shape) > MAX_DIMS:
            raise WireError(f"array shape must be a list of at most {MAX_DIMS} sizes: {shape!r}")
        if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
            raise WireError(f"array shape must hold non-negative integers: {shape!r}")
        if not isinstance(data, bytes):
            raise WireError(f"array data must be bytes, got {type(data).__name__}")
        count = 1
        for n in shape:
            count *= n
        if count * dtype.itemsize != len(data):
            raise WireError(
                f"array of shape {tuple(shape)} and dtype {dtype.str} needs "
                f"{count * dtype.itemsize} bytes, the frame carries {len(data)}"
            )
        return np.frombuffer(data, dtype=dtype).reshape(shape)
    if b"__npgeneric__" in obj:
        dtype = _dtype(obj.get(b"dtype"))
        try:
            return dtype.type(obj.get(b"data"))
        except (TypeError, ValueError, OverflowError) as exc:
            raise WireError(f"bad numpy scalar of dtype {dtype.str}: {exc}") from exc
    return obj


def packb(obj: Any) -> bytes:
    """Encode a message (dicts, lists, strings, numbers, numpy arrays and scalars)."""
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def unpackb(data: bytes | bytearray | memoryview) -> Any:
    """Decode one frame; a malformed one raises `WireError` saying what is wrong.

    msgpack's own limits default to the frame's length, so no declared size can make it
    allocate more than the frame holds.
    """
    try:
        return msgpack.unpackb(data, object_hook=_object_hook, raw=False, strict_map_key=False)
    except WireError:
        raise
    except (msgpack.UnpackException, ValueError, TypeError) as exc:
        raise WireError(f"frame is not valid msgpack: {type(exc).__name__}: {exc}") from exc
