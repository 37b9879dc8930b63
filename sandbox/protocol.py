"""Length-prefixed msgpack frames between the worker (trusted) and a program's process (untrusted).

Frame: 4-byte big-endian length, then a msgpack map. Arrays travel as an extension type, but only
towards the child: whatever the child sends is decoded with extensions refused and checked to be plain
data of bounded depth and size (so that nothing downstream can recurse or blow up on it), then
validated against the call it names.
"""

from __future__ import annotations

import os
import select
import struct
import time

import msgpack
import numpy as np

HEADER = struct.Struct(">I")
MAX_REQUEST_BYTES = 1 << 20  # child -> worker
MAX_REPLY_BYTES = 64 << 20  # worker -> child (frames)
ARRAY_EXT = 1  # an array inline: [dtype, shape, bytes]
SHARED_ARRAY_EXT = 2  # an array in the frame memory: [dtype, shape, offset, nbytes]
ARRAY_DTYPES = frozenset({"|u1", "<f4", "<f8", "<i4", "<i8", "|b1"})
MAX_DEPTH = 8  # a request is a map of a list of (at most) points of numbers: 4 levels
MAX_NODES = 20_000  # values in one plain message
PLAIN_SCALARS = (str, bytes, int, float, bool, type(None))


class ProtocolError(Exception):
    """The peer broke the protocol. `kind`: closed, oversize, malformed, timeout."""

    def __init__(self, kind: str, detail: str = ""):
        super().__init__(f"{kind}: {detail}" if detail else kind)
        self.kind = kind
        self.detail = detail


def _encoder(frames):
    def encode(obj):
        if isinstance(obj, np.ndarray):
            array = obj if obj.dtype.str in ARRAY_DTYPES else obj.astype(np.float64)
            placed = frames.place(array) if frames is not None else None
            if placed is not None:
                return msgpack.ExtType(SHARED_ARRAY_EXT, msgpack.packb([array.dtype.str, list(array.shape), *placed]))
            meta = msgpack.packb([array.dtype.str, list(array.shape), np.ascontiguousarray(array).tobytes()])
            return msgpack.ExtType(ARRAY_EXT, meta)
        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, tuple):
            return list(obj)
        raise TypeError(f"cannot send a {type(obj).__name__}")

    return encode


def _array_decoder(frames):
    def decode(code: int, data: bytes):
        if code == ARRAY_EXT:
            dtype, shape, raw = msgpack.unpackb(data)
            _check_dtype(dtype)
            return np.frombuffer(raw, dtype=np.dtype(dtype)).reshape(shape)
        if code == SHARED_ARRAY_EXT and frames is not None:
            dtype, shape, offset, nbytes = msgpack.unpackb(data)
            _check_dtype(dtype)
            return frames.take(offset, nbytes, dtype, shape)
        raise ProtocolError("malformed", f"unknown extension type {code}")

    return decode


def _check_dtype(dtype: str) -> None:
    if dtype not in ARRAY_DTYPES:
        raise ProtocolError("malformed", f"array dtype {dtype!r} not allowed")


def _refuse_extension(code: int, _data: bytes):
    raise ProtocolError("malformed", f"extension type {code} not accepted from the program")


def pack(message: dict, frames=None) -> bytes:
    """A frame; with a FrameWriter, large arrays go to the frame memory and the message points at them."""
    if frames is not None:
        frames.begin()
    body = msgpack.packb(message, default=_encoder(frames), use_bin_type=True)
    return HEADER.pack(len(body)) + body


def unpack(body: bytes, *, arrays: bool, frames=None) -> dict:
    try:
        message = msgpack.unpackb(
            body,
            raw=False,
            strict_map_key=True,
            ext_hook=_array_decoder(frames) if arrays else _refuse_extension,
        )
    except ProtocolError:
        raise
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise ProtocolError("malformed", f"undecodable frame ({type(exc).__name__})") from None
    if not isinstance(message, dict):
        raise ProtocolError("malformed", "a frame must hold a map")
    if not arrays:
        check_plain(message)
    return message


def check_plain(message: dict) -> None:
    """Plain data only (maps with string keys, lists, scalars), at most MAX_DEPTH deep and MAX_NODES
    values, checked without recursion: a hostile peer sends anything msgpack can encode."""
    pending, nodes = [(message, 1)], 0
    while pending:
        value, depth = pending.pop()
        nodes += 1
        if nodes > MAX_NODES:
            raise ProtocolError("malformed", f"a frame may hold at most {MAX_NODES} values")
        if isinstance(value, PLAIN_SCALARS):
            continue
        if depth >= MAX_DEPTH:
            raise ProtocolError("malformed", f"a frame may nest at most {MAX_DEPTH} levels")
        if isinstance(value, dict):
            if not all(isinstance(key, str) for key in value):
                raise ProtocolError("malformed", "map keys must be strings")
            pending.extend((item, depth + 1) for item in value.values())
        elif isinstance(value, list):
            pending.extend((item, depth + 1) for item in value)
        else:
            raise ProtocolError("malformed", f"a {type(value).__name__} is not plain data")


def send(fd: int, message: dict, *, deadline: float | None = None, frames=None) -> None:
    """Write one frame; with a deadline, a peer that stops reading cannot block the sender forever."""
    data = memoryview(pack(message, frames))
    while data:
        if deadline is not None:
            timeout = deadline - time.monotonic()
            if timeout <= 0 or not select.select([], [fd], [], timeout)[1]:
                raise ProtocolError("timeout", "the peer stopped reading")
        try:
            written = os.write(fd, data[: 1 << 16])
        except BrokenPipeError:
            raise ProtocolError("closed", "the peer closed the channel") from None
        data = data[written:]


def recv(fd: int, *, max_bytes: int, arrays: bool, deadline: float | None = None, frames=None) -> dict:
    (length,) = HEADER.unpack(_read_exactly(fd, HEADER.size, deadline))
    if length > max_bytes:
        raise ProtocolError("oversize", f"frame of {length} bytes exceeds {max_bytes}")
    return unpack(_read_exactly(fd, length, deadline), arrays=arrays, frames=frames)


def _read_exactly(fd: int, size: int, deadline: float | None) -> bytes:
    chunks, remaining = [], size
    while remaining:
        if deadline is not None:
            timeout = deadline - time.monotonic()
            if timeout <= 0 or not select.select([fd], [], [], timeout)[0]:
                raise ProtocolError("timeout", "no frame before the deadline")
        chunk = os.read(fd, min(remaining, 1 << 20))
        if not chunk:
            raise ProtocolError("closed", "the peer closed the channel")
        chunks.append(chunk)
        remaining -= len(chunk)
    return b"".join(chunks)
