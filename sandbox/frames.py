"""Frame memory: a sealed memfd the worker writes images into and the program can only map read-only.

The worker maps it read-write, then seals it against growing, shrinking and any future writable
mapping or write(); the program's process receives the descriptor and maps it read-only. Requests are
synchronous, so one region is enough: the program copies a frame out before it asks for anything else.
"""

from __future__ import annotations

import fcntl
import mmap
import os

import numpy as np

CAPACITY_BYTES = 32 << 20
INLINE_BELOW_BYTES = 16 << 10  # small arrays travel inline in the message
F_SEAL_SEAL, F_SEAL_SHRINK, F_SEAL_GROW, F_SEAL_FUTURE_WRITE = 0x1, 0x2, 0x4, 0x10


class FrameWriter:
    """The worker's side."""

    def __init__(self, capacity: int = CAPACITY_BYTES):
        self.fd = os.memfd_create("encore-frames", os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
        os.ftruncate(self.fd, capacity)
        self.capacity = capacity
        self._map = mmap.mmap(self.fd, capacity, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        fcntl.fcntl(self.fd, fcntl.F_ADD_SEALS, F_SEAL_SHRINK | F_SEAL_GROW | F_SEAL_FUTURE_WRITE | F_SEAL_SEAL)
        self._cursor = 0

    def begin(self) -> None:
        """A new message: its arrays are laid out from the start again."""
        self._cursor = 0

    def place(self, array: np.ndarray) -> tuple[int, int] | None:
        """Copy an array into the region; (offset, nbytes), or None if it should travel inline."""
        nbytes = array.nbytes
        if nbytes < INLINE_BELOW_BYTES or self._cursor + nbytes > self.capacity:
            return None
        offset = self._cursor
        self._map[offset:offset + nbytes] = np.ascontiguousarray(array).tobytes()
        self._cursor = (offset + nbytes + 63) & ~63
        return offset, nbytes

    def close(self) -> None:
        self._map.close()
        os.close(self.fd)


class FrameReader:
    """The program's side: a read-only view; every array is copied out at once."""

    def __init__(self, fd: int):
        size = os.fstat(fd).st_size
        self._map = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ)

    def take(self, offset: int, nbytes: int, dtype: str, shape: list[int]) -> np.ndarray:
        return np.frombuffer(self._map, dtype=np.dtype(dtype), count=nbytes // np.dtype(dtype).itemsize,
                             offset=offset).reshape(shape).copy()
