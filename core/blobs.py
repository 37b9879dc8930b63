"""Content-addressed files under the data directory: <data_dir>/<kind>/<sha256[:2]>/<sha256><suffix>."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path


class BlobStore:
    def __init__(self, root: Path):
        self.root = Path(root)

    def path(self, kind: str, sha256: str, suffix: str = "") -> Path:
        return self.root / kind / sha256[:2] / f"{sha256}{suffix}"

    def put(self, kind: str, data: bytes, suffix: str = "") -> str:
        sha256 = hashlib.sha256(data).hexdigest()
        target = self.path(kind, sha256, suffix)
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=target.parent, delete=False) as tmp:
                tmp.write(data)
            os.replace(tmp.name, target)  # atomic: a reader never sees half a blob
        return sha256

    def adopt(self, kind: str, source: Path, sha256: str, suffix: str = "") -> Path:
        """Move an already-hashed temporary file into the store."""
        target = self.path(kind, sha256, suffix)
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.exists():
            source.unlink()
        else:
            os.replace(source, target)
        return target

    def read(self, kind: str, sha256: str, suffix: str = "") -> bytes:
        return self.path(kind, sha256, suffix).read_bytes()


# What workers store with each episode's result (worker/video.py writes them under these names).
FRAMES, FRAME_SUFFIX = "frames", ".jpg"
VIDEOS, VIDEO_SUFFIX, VIDEO_MEDIA_TYPE = "videos", ".webm", "video/webm"
MEDIA_CACHE = "private, max-age=31536000, immutable"  # HTTP caching of a blob: content-addressed, behind a key
# A task's start frame per axis (rendered by a worker's start_frames job, served by the dashboard), by name:
# <data_dir>/start-frames/<task>.<axis>.<spec key>.png
START_FRAMES = "start-frames"


def start_frame_path(root: Path, name: str) -> Path:
    if not name or "/" in name or name.startswith(".") or not name.endswith(".png"):
        raise ValueError(f"bad start-frame name {name!r}")
    return Path(root) / START_FRAMES / name
