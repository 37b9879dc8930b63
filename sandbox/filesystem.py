"""The child's view of the filesystem: in its own mount namespace, a new root holding only the paths
it may read, each bind-mounted read-only at its own path, and nothing else (not even for `stat`).

A policy program gets an empty root; analysis code gets the standard library, the packages it may
import and its workspace. Called by the child after it has entered a new mount namespace, while it
still has the privilege to mount (as root, or inside its own user namespace).
"""

from __future__ import annotations

import ctypes
import os
import tempfile

MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 1, 2, 4, 8
MS_REMOUNT, MS_BIND, MS_REC, MS_PRIVATE = 32, 4096, 16384, 1 << 18
LOCKED_DOWN = MS_NOSUID | MS_NODEV

# Where the new root is mounted (in the child's namespace only; on the host it stays an empty directory).
ROOT = os.path.join(tempfile.gettempdir(), f"encore-jail-root-{os.getuid()}")

_libc = ctypes.CDLL(None, use_errno=True)


def prepare() -> None:
    """Make the (empty) mount point; the zygote calls this once."""
    os.makedirs(ROOT, mode=0o755, exist_ok=True)


def confine(readable: list[str], workspace: str | None) -> None:
    """Change root to a read-only tmpfs holding `readable` (and the workspace), read-only."""
    _mount(None, "/", None, MS_REC | MS_PRIVATE)  # nothing below leaks back to the host's namespace
    _mount("encore-root", ROOT, "tmpfs", LOCKED_DOWN | MS_NOEXEC, "size=64k,mode=0755")
    for path in sorted({*readable, *([workspace] if workspace else [])}):
        _bind_read_only(path, ROOT + path)
    for nested in _nested_site_packages(readable):  # a base interpreter's own site-packages stays hidden
        _mount("encore-hidden", ROOT + nested, "tmpfs", LOCKED_DOWN | MS_NOEXEC | MS_RDONLY, "size=4k,mode=0555")
    _mount(None, ROOT, None, MS_REMOUNT | MS_RDONLY | LOCKED_DOWN | MS_NOEXEC)
    os.chroot(ROOT)
    os.chdir("/")


def _bind_read_only(source: str, target: str) -> None:
    if os.path.isdir(source):
        os.makedirs(target, exist_ok=True)
    else:
        os.makedirs(os.path.dirname(target), exist_ok=True)
        open(target, "a").close()
    _mount(source, target, None, MS_BIND | MS_REC)
    _mount(None, target, None, MS_REMOUNT | MS_BIND | MS_RDONLY | LOCKED_DOWN)


def _nested_site_packages(readable: list[str]) -> list[str]:
    return [os.path.join(path, name) for path in readable for name in ("site-packages", "dist-packages")
            if os.path.isdir(os.path.join(path, name))]


def _mount(source: str | None, target: str, fstype: str | None, flags: int, data: str | None = None) -> None:
    encode = lambda text: text.encode() if text is not None else None  # noqa: E731
    if _libc.mount(encode(source), encode(target), encode(fstype), ctypes.c_ulong(flags), encode(data)) != 0:
        errno = ctypes.get_errno()
        raise OSError(errno, f"mount {source or ''} on {target}: {os.strerror(errno)}")
