"""The episode videos' own process. Once a worker has recorded an episode's result it hands the episode's
recording (worker/video.py: the pose states, the model's changeable fields) to this process and goes on
with the next episode; the process, one per worker, started on first use at the lowest CPU priority and
free to run on any CPU (not pinned to the worker's), draws the frames, encodes the WebM and stores it in
the media store; the worker attaches each finished video to its episode (queue.record_video) between
episodes. Where no CPU is idle, the process's work waits; past MAX_PENDING videos in flight the worker
waits for the oldest, so a saturated machine degrades to drawing videos in turn, never to a backlog.

The model goes over once per model content (its MJB), then only the fields an episode's reset may change.
Everything crossing is the worker's own data (states and models from the trusted side), pickled between
two trusted processes.
"""

from __future__ import annotations

import hashlib
import logging
import multiprocessing
import os
import signal
import tempfile
import time
import weakref
from collections import OrderedDict

import numpy as np

log = logging.getLogger("encore.video")
MAX_PENDING = 4  # videos handed over and not yet finished, before the worker waits for the oldest
MAX_MODELS = 4  # models the process keeps loaded
CLOSE_SECONDS = 2.0  # at shutdown (a stopping worker has STOP_SECONDS in all): what is left then is dropped


class VideoWorker:
    """The worker's side: `submit` a recording under a tag, collect `finished` (tag, sha256 or None, seconds)."""

    def __init__(self, data_dir):
        self.data_dir = str(data_dir)
        self._process = None
        self._conn = None
        self._pending: OrderedDict[int, object] = OrderedDict()  # ticket -> tag
        self._done: list[tuple] = []
        self._tickets = 0
        self._sent_models: set[str] = set()
        self._keys: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # model -> its content key

    def submit(self, tag, model, recording: dict) -> None:
        self._start()
        while len(self._pending) >= MAX_PENDING:
            self._receive(block=True)
        key = self._key(model)
        if key not in self._sent_models:
            self._conn.send(("model", key, _mjb(model)))
            self._sent_models.add(key)
        self._tickets += 1
        self._pending[self._tickets] = tag
        self._conn.send(("video", self._tickets, key, recording))

    def finished(self, wait: bool = False, timeout: float = CLOSE_SECONDS) -> list[tuple]:
        """Videos done since the last call; with `wait`, every pending one (up to `timeout` seconds)."""
        deadline = time.monotonic() + timeout
        while self._pending and (self._conn.poll(0) or (wait and self._conn.poll(max(deadline - time.monotonic(), 0)))):
            self._receive(block=False)
        done, self._done = self._done, []
        return done

    def close(self) -> list[tuple]:
        """Finish what is pending (a bounded wait), stop the process; what finished."""
        if self._process is None:
            return []
        done = self.finished(wait=True)
        try:
            self._conn.send(None)
        except OSError:
            pass
        self._process.join(2.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()
        self._process = self._conn = None
        if self._pending:
            log.warning("%d episode videos left undrawn at shutdown", len(self._pending))
            self._pending.clear()
        return done

    def _start(self) -> None:
        if self._process is not None and self._process.is_alive():
            return
        if self._process is not None:  # it died: what it held is gone, and so are its models
            log.error("the video process died; starting another (%d videos lost)", len(self._pending))
            self._pending.clear()
        context = multiprocessing.get_context("spawn")  # a fresh interpreter: no GL state inherited
        self._conn, theirs = context.Pipe()
        self._process = context.Process(target=_main, args=(theirs, self.data_dir), name="encore-video", daemon=True)
        self._process.start()
        theirs.close()
        self._sent_models.clear()

    def _receive(self, block: bool) -> None:
        if not block and not self._conn.poll(0):
            return
        try:
            ticket, sha256, seconds = self._conn.recv()
        except (EOFError, OSError):
            self._start()
            return
        tag = self._pending.pop(ticket, None)
        if tag is not None:
            self._done.append((tag, sha256, seconds))

    def _key(self, model) -> str:
        if model not in self._keys:
            self._keys[model] = _content_key(model)
        return self._keys[model]


def _content_key(model) -> str:
    """What fixes a model's drawing besides the changeable fields: its structure and its geometry."""
    digest = hashlib.blake2b(digest_size=16)
    for name in ("nq", "nbody", "ngeom", "nsite", "ncam", "nlight", "nmat", "nmesh", "ntex", "nmocap"):
        digest.update(str(getattr(model, name)).encode())
    for array in (model.geom_type, model.geom_dataid, model.geom_matid, model.geom_group, model.geom_bodyid,
                  model.mesh_vert, model.mesh_face, model.tex_data, model.hfield_data, model.cam_bodyid):
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def _mjb(model) -> bytes:
    import mujoco

    buffer = np.empty(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buffer)
    return buffer.tobytes()


# --- the process ---------------------------------------------------------------------------------
def _main(conn, data_dir: str) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the worker, which then stops this process
    os.sched_setaffinity(0, range(os.cpu_count() or 1))  # any CPU, not the worker's alone
    os.nice(19)
    try:  # below the workers, which run at niceness 19 too: it takes only a CPU that nothing else wants
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except OSError:
        pass
    import worker  # noqa: F401  (headless rendering before mujoco)
    from core.blobs import BlobStore

    store = BlobStore(data_dir)
    models: OrderedDict[str, tuple] = OrderedDict()
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        if message[0] == "model":
            _, key, mjb = message
            models[key] = _load(mjb)
            while len(models) > MAX_MODELS:
                models.popitem(last=False)
            continue
        _, ticket, key, recording = message
        started = time.process_time()
        sha256 = _render(models.get(key), recording, store)
        conn.send((ticket, sha256, time.process_time() - started))


def _load(mjb: bytes):
    import mujoco

    with tempfile.NamedTemporaryFile(suffix=".mjb") as file:
        file.write(mjb)
        file.flush()
        model = mujoco.MjModel.from_binary_path(file.name)
    return model, mujoco.MjData(model), {}


def _render(loaded, recording: dict, store) -> str | None:
    from worker import video
    from worker.backends.cameras import CameraRig

    if loaded is None or not recording["states"]:
        return None
    model, data, rigs = loaded
    try:
        for name, values in recording["fields"].items():
            getattr(model, name)[...] = values
        rig = rigs.get(recording["size"])
        if rig is None:
            rig = rigs[recording["size"]] = CameraRig(model, data, base_body=None, size=recording["size"])
            if recording["groups"] is not None:
                rig.renderer.option.geomgroup[:] = recording["groups"]
                rig.renderer.option.sitegroup[:] = 0
        frames = video.draw(rig, data, recording["camera"], recording["states"], recording["turns"])
        encoded = video.encode_video(frames, recording["fps"])
        return store.put(video.VIDEOS, encoded, video.VIDEO_SUFFIX) if encoded else None
    except Exception as exc:  # a video is never worth an episode, nor this process
        log.warning("episode video not drawn: %s: %s", type(exc).__name__, exc)
        return None
