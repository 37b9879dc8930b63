"""Episode media, recorded in the worker: a video of the episode from a scene camera, and the frames the
program captured. Both are stored content-addressed under the data directory (core/blobs.py layout):
videos/<sha256>.webm and frames/<sha256>.jpg. The episode row keeps the video's hash; each capture
entry of the trace keeps its frame's hash under "frame".

The video is WebM/VP8: OpenCV's FFmpeg build here has no H.264 encoder (its 'avc1' writer does not
open) and its MPEG-4 Part 2 ('mp4v') output does not play in Chromium; VP8 in WebM plays in every
browser. Frames come every FRAME_INTERVAL_S of simulated time (5 a second), 160x160, so the video
plays at the episode's own pace. A frame costs ~10-20 ms of llvmpipe rendering whatever its size
(drawing dominates, not pixels), ten times a Meta-World control step: the rate is what keeps the cost
modest. ENCORE_EPISODE_MEDIA=false turns recording off.

Also `python -m worker.video start-frames` (a JSON list on stdin), which the dashboard runs to render
a task's start frame per axis out of its own process.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from core.blobs import FRAME_SUFFIX, FRAMES, VIDEO_SUFFIX, VIDEOS, BlobStore  # noqa: F401 (the layout)
from worker.backends.base import Backend
from worker.backends.cameras import CameraRig

log = logging.getLogger("encore.video")

VIDEO_SIZE = 160
START_FRAME_SIZE = 256
FRAME_INTERVAL_S = 0.2
MAX_VIDEO_FRAMES = 900
MAX_STORED_CAPTURES = 60
JPEG_QUALITY = 85
FOURCC = "VP80"

def scene_rig(backend: Backend, size: int) -> CameraRig:
    rig = CameraRig(backend.model, backend.data, base_body=None, size=size)
    groups = backend.descriptor.visual_geom_groups
    if groups is not None:  # what the backend's own captures draw (e.g. no marker sites)
        rig.renderer.option.geomgroup[:] = groups
        rig.renderer.option.sitegroup[:] = 0
    return rig


def upright(backend: Backend, rgb: np.ndarray) -> np.ndarray:
    """Programs get the raw frames; people get them upright (some scene cameras are mounted upside down)."""
    turns = backend.descriptor.upright_turns
    return np.ascontiguousarray(np.rot90(rgb, turns)) if turns else rgb


class Recorder:
    """Installed on a backend for one episode: a scene-camera frame every few control steps (through
    the backend's step hook) and a copy of each frame the program captures (through the session's)."""

    def __init__(self, backend: Backend, size: int = VIDEO_SIZE):
        self.backend, self.size = backend, size
        self.camera = backend.descriptor.scene_camera
        interval = backend.descriptor.video_interval_s or FRAME_INTERVAL_S  # a heavy scene may ask for fewer
        self.every = max(1, round(interval / backend.control_period))
        self.fps = 1.0 / (self.every * backend.control_period)
        self.frames: list[np.ndarray] = []
        self.captures: list[tuple[int, np.ndarray]] = []  # (trace index, rgb)
        self.seconds = 0.0  # rendering, encoding and storing
        self.failure: str | None = None
        self._rig: CameraRig | None = None
        self._last_step: int | None = None
        if self.camera is not None:
            backend.step_hook = self._on_step
            self._grab()

    def _on_step(self, backend: Backend) -> None:
        if backend.steps % self.every == 0:
            self._grab()

    def _grab(self) -> None:
        if self.failure is not None or len(self.frames) >= MAX_VIDEO_FRAMES:
            return
        started = time.perf_counter()
        try:
            if self._rig is None:
                self._rig = scene_rig(self.backend, self.size)
            self.frames.append(upright(self.backend, self._rig.rgb(self.camera)))
            self._last_step = self.backend.steps
        except Exception as exc:  # a video is never worth an episode
            self.failure = f"{type(exc).__name__}: {exc}"
            log.warning("episode video disabled: %s", self.failure)
        finally:
            self.seconds += time.perf_counter() - started

    def on_capture(self, trace_index: int, frame: dict) -> None:
        if len(self.captures) < MAX_STORED_CAPTURES:
            self.captures.append((trace_index, np.array(frame["rgb"], dtype=np.uint8, copy=True)))

    def finish(self) -> None:
        """The last frame shows the end state; then the backend is let go."""
        if self.camera is not None and self._last_step != self.backend.steps:
            self._grab()
        self.backend.step_hook = None

    def store(self, store: BlobStore, trace: list[dict]) -> str | None:
        """Write the captured frames (their hashes into the trace) and the video; the video's sha256."""
        started = time.perf_counter()
        try:
            for index, rgb in self.captures:
                if index < len(trace) and trace[index].get("call") == "capture":
                    trace[index]["frame"] = store.put(FRAMES, encode_jpeg(rgb), FRAME_SUFFIX)
            data = encode_video(self.frames, self.fps) if self.frames else None
            return store.put(VIDEOS, data, VIDEO_SUFFIX) if data else None
        except Exception as exc:
            log.warning("episode media not stored: %s: %s", type(exc).__name__, exc)
            return None
        finally:
            self.seconds += time.perf_counter() - started


def encode_jpeg(rgb: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return data.tobytes()


def encode_png(rgb: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return data.tobytes()


def encode_video(frames: list[np.ndarray], fps: float) -> bytes | None:
    """WebM (VP8) bytes of RGB frames, or None where this OpenCV cannot write it."""
    height, width = frames[0].shape[:2]
    with tempfile.TemporaryDirectory(prefix="encore-video-") as directory:
        path = os.path.join(directory, "episode.webm")
        writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*FOURCC), fps, (width, height))
        if not writer.isOpened():
            log.warning("this OpenCV cannot write %s WebM; no episode videos", FOURCC)
            return None
        try:
            for frame in frames:
                writer.write(np.ascontiguousarray(frame[..., ::-1]))
        finally:
            writer.release()
        return Path(path).read_bytes()


def start_frame(backend_name: str, env_name: str, seed: int, *, scene: dict, cameras: list[str], horizon: int,
                size: int = START_FRAME_SIZE) -> bytes:
    """PNG of the scene camera's view of one seed's start state."""
    from worker.backends import make_backend

    backend = make_backend(backend_name, env_name, seed, horizon=horizon, cameras=cameras, scene=scene)
    try:
        rig = scene_rig(backend, size)
        return encode_png(upright(backend, rig.rgb(backend.descriptor.scene_camera)))
    finally:
        backend.close()


def _start_frames_main() -> int:
    """Render the start frames a JSON list on stdin asks for ({backend, env_name, seed, scene, cameras,
    horizon, out}), each written atomically to its `out`."""
    import warnings

    warnings.filterwarnings("ignore")
    failures = 0
    for item in json.load(sys.stdin):
        try:
            data = start_frame(item["backend"], item["env_name"], int(item["seed"]), scene=item.get("scene") or {},
                               cameras=list(item["cameras"]), horizon=int(item["horizon"]))
        except Exception as exc:
            print(f"{item.get('out')}: {type(exc).__name__}: {exc}", file=sys.stderr)
            failures += 1
            continue
        out = Path(item["out"])
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out.parent, delete=False, suffix=".tmp") as tmp:
            tmp.write(data)
        os.replace(tmp.name, out)
    return 1 if failures else 0


if __name__ == "__main__":
    if sys.argv[1:] != ["start-frames"]:
        sys.exit("usage: python -m worker.video start-frames < requests.json")
    sys.exit(_start_frames_main())
