"""Episode media, recorded in the worker: a video of the episode from a scene camera, and the frames the
program captured. Both are stored content-addressed under the data directory (core/blobs.py layout):
videos/<sha256>.webm and frames/<sha256>.jpg. The episode row keeps the video's hash; each capture
entry of the trace keeps its frame's hash under "frame".

The video is WebM/VP8: OpenCV's FFmpeg build here has no H.264 encoder (its 'avc1' writer does not
open) and its MPEG-4 Part 2 ('mp4v') output does not play in Chromium; VP8 in WebM plays in every
browser. Frames come every FRAME_INTERVAL_S of simulated time (5 a second), 160x160, so the video
plays at the episode's own pace. A frame costs ~10-20 ms of llvmpipe rendering whatever its size
(drawing dominates, not pixels), ten times a Meta-World control step; so during the episode only the
simulator's pose state is copied at those instants (microseconds), and the frames are drawn from the
copies and encoded after the episode's result is recorded, in the worker's video process
(worker/video_worker.py), and the worker then attaches the video to the result.
ENCORE_EPISODE_MEDIA=false turns recording off.

Also a task's start frame (`start_frame`), which a worker renders for the dashboard (worker/start_frames.py).
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
import weakref
from pathlib import Path

import cv2
import mujoco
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
# What a video frame is drawn from: the joints' positions and the mocap bodies' poses (kinematics follow).
POSE_STATE = mujoco.mjtState.mjSTATE_QPOS | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT
# What a backend's reset may change in the model itself, besides the state (Meta-World moves its goal site and
# objects' bodies per layout, LIBERO its fixtures, Lift sizes its cube, robosuite colours its sites).
MUTABLE_MODEL_FIELDS = ("body_pos", "body_quat", "geom_pos", "geom_quat", "geom_size", "geom_rgba", "site_pos",
                        "site_quat", "site_size", "site_rgba", "cam_pos", "cam_quat", "light_pos", "light_dir",
                        "mat_rgba")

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
    """Installed on a backend for one episode: the simulator's pose state every few control steps (a copy
    of a few hundred numbers, through the backend's step hook) and a copy of each frame the program
    captures (through the session's). Nothing is drawn during the episode: `store_video` draws the scene
    camera's frames from those states and encodes them afterwards, once the episode's result is recorded."""

    def __init__(self, backend: Backend, size: int = VIDEO_SIZE):
        self.backend, self.size = backend, size
        self.camera = backend.descriptor.scene_camera
        interval = backend.descriptor.video_interval_s or FRAME_INTERVAL_S  # a heavy scene may ask for fewer
        self.every = max(1, round(interval / backend.control_period))
        self.fps = 1.0 / (self.every * backend.control_period)
        self.states: list[np.ndarray] = []
        self.captures: list[tuple[int, np.ndarray]] = []  # (trace index, rgb)
        self.seconds = 0.0  # on the episode's path: copying states and frames, storing the frames
        self.video_seconds = 0.0  # after it: drawing, encoding and storing the video
        self.failure: str | None = None
        self._last_step: int | None = None
        if self.camera is not None:
            backend.step_hook = self._on_step
            self._snapshot()

    def _on_step(self, backend: Backend) -> None:
        if backend.steps % self.every == 0:
            self._snapshot()

    def _snapshot(self) -> None:
        if len(self.states) >= MAX_VIDEO_FRAMES:
            return
        started = time.perf_counter()
        model = self.backend.model
        state = np.empty(mujoco.mj_stateSize(model, POSE_STATE))
        mujoco.mj_getState(model, self.backend.data, state, POSE_STATE)
        self.states.append(state)
        self._last_step = self.backend.steps
        self.seconds += time.perf_counter() - started

    def on_capture(self, trace_index: int, frame: dict) -> None:
        if len(self.captures) < MAX_STORED_CAPTURES:
            self.captures.append((trace_index, np.array(frame["rgb"], dtype=np.uint8, copy=True)))

    def finish(self) -> None:
        """The last state shows the end of the episode; then the backend is let go of."""
        if self.camera is not None and self._last_step != self.backend.steps:
            self._snapshot()
        self.backend.step_hook = None

    def store_captures(self, store: BlobStore, trace: list[dict]) -> None:
        """Write the captured frames, their hashes into the trace (before the result is recorded)."""
        started = time.perf_counter()
        try:
            for index, rgb in self.captures:
                if index < len(trace) and trace[index].get("call") == "capture":
                    trace[index]["frame"] = store.put(FRAMES, encode_jpeg(rgb), FRAME_SUFFIX)
        except Exception as exc:
            log.warning("captured frames not stored: %s: %s", type(exc).__name__, exc)
        finally:
            self.seconds += time.perf_counter() - started

    def store_video(self, store: BlobStore) -> str | None:
        """Draw the video from the recorded states, encode and store it; its sha256. The backend's model must
        still be the episode's (before the world is reset for another episode)."""
        started = time.perf_counter()
        try:
            frames = self.frames()
            data = encode_video(frames, self.fps) if frames else None
            return store.put(VIDEOS, data, VIDEO_SUFFIX) if data else None
        except Exception as exc:  # a video is never worth an episode
            log.warning("episode video not stored: %s: %s", type(exc).__name__, exc)
            return None
        finally:
            self.video_seconds += time.perf_counter() - started

    def frames(self) -> list[np.ndarray]:
        """The scene camera's view of each recorded state, drawn on a scratch copy of the simulator's data."""
        if not self.states:
            return []
        _, data, rig = _scene_view(self.backend, self.size)
        return draw(rig, data, self.camera, self.states, self.backend.descriptor.upright_turns)

    def recording(self) -> dict:
        """What another process needs to draw and encode the video (worker/video_worker.py): the model's
        fields that an episode's reset may change, the states, and how to draw them."""
        model = self.backend.model
        return {"fields": {name: np.array(getattr(model, name)) for name in MUTABLE_MODEL_FIELDS},
                "states": self.states, "camera": self.camera, "size": self.size, "fps": self.fps,
                "turns": self.backend.descriptor.upright_turns, "groups": self.backend.descriptor.visual_geom_groups}


def draw(rig: CameraRig, data: mujoco.MjData, camera: str, states: list[np.ndarray], turns: int) -> list[np.ndarray]:
    """`camera`'s view of each pose state, upright: drawn on `data` (the rig's) with its kinematics computed."""
    frames = []
    for state in states:
        mujoco.mj_setState(rig.model, data, state, POSE_STATE)
        mujoco.mj_forward(rig.model, data)
        rgb = rig.rgb(camera)
        frames.append(np.ascontiguousarray(np.rot90(rgb, turns)) if turns else rgb)
    return frames


# A backend's scene camera, kept with the backend for as long as it lives (a warm world's next episode
# draws with the same rig): its model, a scratch MjData the video's states are loaded into, and the rig.
_scene_views: "weakref.WeakKeyDictionary[Backend, tuple]" = weakref.WeakKeyDictionary()


def _scene_view(backend: Backend, size: int) -> tuple:
    view = _scene_views.get(backend)
    if view is None or view[0] is not backend.model or view[2].size != size:
        data = mujoco.MjData(backend.model)
        rig = CameraRig(backend.model, data, base_body=None, size=size)
        groups = backend.descriptor.visual_geom_groups
        if groups is not None:
            rig.renderer.option.geomgroup[:] = groups
            rig.renderer.option.sitegroup[:] = 0
        view = _scene_views[backend] = (backend.model, data, rig)
    return view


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
