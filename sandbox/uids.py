"""A pool of unprivileged uids, one per running child, shared by every zygote on the host.

Two children with the same uid could act on each other wherever a check is by uid (resource limits,
affinity, signals), so a root worker gives each child its own. A uid is held by an exclusive `flock`
on its file in a root-only directory: the kernel drops the lock when its holder closes the file or
dies, so a crashed zygote never leaks a uid. The uids have no account; nothing on the host owns files
under them.
"""

from __future__ import annotations

import fcntl
import os
import random
from dataclasses import dataclass

FIRST_UID = 0x70000000  # far above system, user and subordinate (container) ranges
POOL_SIZE = 4096
DIRECTORY = "/run/encore-uids"


class PoolExhausted(Exception):
    pass


@dataclass(frozen=True)
class UidPool:
    first: int
    size: int
    directory: str

    @classmethod
    def default(cls) -> "UidPool":
        return cls(FIRST_UID, POOL_SIZE, DIRECTORY)

    def describe(self) -> str:
        return f"{self.first}-{self.first + self.size - 1}"

    def take(self) -> tuple[int, int]:
        """A free uid and the descriptor that holds it (close it to give the uid back)."""
        os.makedirs(self.directory, mode=0o700, exist_ok=True)
        start = random.randrange(self.size)
        for offset in range(self.size):
            uid = self.first + (start + offset) % self.size
            fd = os.open(os.path.join(self.directory, str(uid)), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            return uid, fd
        raise PoolExhausted(f"all {self.size} uids of the pool {self.describe()} are in use")
