"""The same-host transport: small control frames over a Unix socket, arrays in shared memory.

Per connection the server creates two files in /dev/shm (requests, replies), mmapped by both
sides and unlinked when the connection ends. A request is the same observation dict as on the
websocket, except that each array of 4 KB or more among its values and its maps' values (the
images) is replaced by `{"__shm__": True, "offset", "dtype", "shape"}` pointing into the
request segment; the server reads those as numpy views (no copy)
and answers the same way through the reply segment. Control frames are a 4-byte big-endian
length then msgpack (`rtvla.wire.codec`), bounded by `MAX_CONTROL_BYTES`.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import mmap
import os
import socket
import struct
import uuid
from typing import Any

import numpy as np

from rtvla.wire import codec

MAX_CONTROL_BYTES = 1 << 20
INLINE_BYTES = 4096  # smaller arrays travel inside the control frame
ALIGN = 64
SHM_DIR = "/dev/shm"
_LEN = struct.Struct(">I")


def socket_address(name: str) -> str:
    """Linux abstract socket for shm://name (no file to clean up)."""
    if not name or "/" in name or "\0" in name:
        raise ValueError(f"bad shm name {name!r} (non-empty, no '/')")
    return f"\0rtvla-shm-{name}"


class Segment:
    """A shared-memory file mapped into this process."""

    def __init__(self, path: str, size: int | None = None) -> None:
        self.path = path
        flags = os.O_RDWR | (os.O_CREAT | os.O_EXCL if size is not None else 0)
        fd = os.open(path, flags, 0o600)
        try:
            if size is not None:
                os.ftruncate(fd, size)
            self.size = os.fstat(fd).st_size
            self.map = mmap.mmap(fd, self.size)
        finally:
            os.close(fd)
        self.owner = size is not None
        self.view = memoryview(self.map)

    @classmethod
    def create(cls, tag: str, size: int) -> Segment:
        return cls(os.path.join(SHM_DIR, f"rtvla-{tag}-{uuid.uuid4().hex[:12]}"), size)

    def close(self) -> None:
        self.view.release()
        with contextlib.suppress(BufferError):  # a numpy view still exists: unmapped at exit
            self.map.close()
        if self.owner:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)


class ArenaWriter:
    """Writes arrays one after another into a segment, replacing them by descriptors."""

    def __init__(self, segment: Segment) -> None:
        self.segment = segment
        self.offset = 0

    def reset(self) -> None:
        self.offset = 0

    def put(self, arr: np.ndarray) -> dict:
        arr = np.asarray(arr)
        if arr.dtype.kind not in codec.ALLOWED_KINDS:
            raise codec.WireError(f"cannot send an array of dtype {arr.dtype} (numeric only)")
        start = -(-self.offset // ALIGN) * ALIGN
        end = start + arr.nbytes
        if end > self.segment.size:
            raise codec.WireError(
                f"arrays need more than the {self.segment.size}-byte shared-memory segment"
            )
        dst = np.ndarray(arr.shape, arr.dtype, buffer=self.segment.map, offset=start)
        dst[...] = arr
        self.offset = end
        return {"__shm__": True, "offset": start, "dtype": arr.dtype.str, "shape": list(arr.shape)}

    def replace(self, message: dict) -> dict:
        """A copy of `message` with the numpy arrays of `INLINE_BYTES` or more among its
        values, and the values of its maps (`images`), moved into the segment. Smaller or
        deeper arrays ride inline in the control frame, as on the websocket."""
        out = {}
        for key, value in message.items():
            t = type(value)
            if t is np.ndarray and value.nbytes >= INLINE_BYTES:
                value = self.put(value)
            elif t is dict:
                value = {
                    k: self.put(v) if type(v) is np.ndarray and v.nbytes >= INLINE_BYTES else v
                    for k, v in value.items()
                }
            out[key] = value
        return out


def resolve(message: Any, segment: Segment) -> Any:
    """Descriptors (values of the message and of its maps) back into numpy views of
    `segment`, bounds-checked."""
    if type(message) is not dict:
        return message
    out = {}
    for key, value in message.items():
        if type(value) is dict:
            if value.get("__shm__") is True:
                value = _view(value, segment)
            else:
                value = {
                    k: _view(v, segment) if type(v) is dict and v.get("__shm__") is True else v
                    for k, v in value.items()
                }
        out[key] = value
    return out


def _view(desc: dict, segment: Segment) -> np.ndarray:
    dtype = codec._dtype(desc.get("dtype"))
    shape = desc.get("shape")
    offset = desc.get("offset")
    if not isinstance(shape, list) or not all(type(n) is int and n >= 0 for n in shape):
        raise codec.WireError(f"shared-memory array shape must be non-negative integers: {shape}")
    if type(offset) is not int or offset < 0:
        raise codec.WireError(f"shared-memory array offset must be >= 0: {offset!r}")
    if offset + math.prod(shape) * dtype.itemsize > segment.size:
        raise codec.WireError(
            f"shared-memory array of shape {tuple(shape)} at offset {offset} runs past the "
            f"{segment.size}-byte segment"
        )
    return np.ndarray(tuple(shape), dtype, buffer=segment.map, offset=offset)


def listening_socket(name: str) -> socket.socket:
    """A bound, listening Unix socket for shm://name (made here: uvloop refuses abstract
    addresses given as a path)."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.bind(socket_address(name))
        sock.listen(64)
    except OSError:
        sock.close()
        raise
    sock.setblocking(False)
    return sock


def connected_socket(name: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.connect(socket_address(name))  # local: completes or fails at once
    except OSError:
        sock.close()
        raise
    sock.setblocking(False)
    return sock


async def read_frame(reader: asyncio.StreamReader) -> bytes:
    head = await reader.readexactly(_LEN.size)
    (length,) = _LEN.unpack(head)
    if length > MAX_CONTROL_BYTES:
        raise codec.WireError(f"control frame of {length} bytes exceeds {MAX_CONTROL_BYTES}")
    return await reader.readexactly(length)


def frame(payload: bytes) -> bytes:
    if len(payload) > MAX_CONTROL_BYTES:
        raise codec.WireError(f"control frame of {len(payload)} bytes exceeds {MAX_CONTROL_BYTES}")
    return _LEN.pack(len(payload)) + payload
