"""The analysis runtime: an agent's own Python, studying its cell's packs, in a jailed child.

The packs are the working directory, read-only (Landlock; opens that would write are killed by the
filter). `show(image)` returns an image to the agent; matplotlib figures left open are returned too.
Everything else the code learns it prints.
"""

from __future__ import annotations

import io
import linecache
import sys

import numpy as np

from sandbox import protocol
from sandbox.child import program_traceback

ANALYSIS_FILENAME = "analysis.py"
MAX_IMAGES = 8


class _Images:
    def __init__(self, up_fd: int):
        self._up, self.sent = up_fd, 0

    def send(self, png: bytes, name: str) -> None:
        if self.sent >= MAX_IMAGES:
            print(f"[show] more than {MAX_IMAGES} images: {name!r} dropped", file=sys.stderr)
            return
        self.sent += 1
        protocol.send(self._up, {"op": "image", "name": str(name)[:80], "png": png})

    def show(self, image, name: str | None = None) -> None:
        """Return an image (an HxW or HxWx3 array, RGB; floats in 0..1 or uint8) to the agent."""
        import cv2

        array = np.asarray(image)
        if array.dtype != np.uint8:
            array = np.clip(array * (255.0 if array.max(initial=0) <= 1.0 else 1.0), 0, 255).astype(np.uint8)
        if array.ndim == 3:
            array = array[..., ::-1]  # OpenCV writes BGR
        ok, data = cv2.imencode(".png", array)
        if ok:
            self.send(data.tobytes(), name or f"image {self.sent + 1}")

    def figures(self) -> None:
        """Send every matplotlib figure the code left open."""
        pyplot = sys.modules.get("matplotlib.pyplot")
        if pyplot is None:
            return
        for number in pyplot.get_fignums():
            buffer = io.BytesIO()
            pyplot.figure(number).savefig(buffer, format="png", dpi=80)
            self.send(buffer.getvalue(), f"figure {number}")
        pyplot.close("all")


def main(down_fd: int, up_fd: int, _frames_fd: int) -> None:
    protocol.send(up_fd, {"op": "hello"})
    start = protocol.recv(down_fd, max_bytes=protocol.MAX_REPLY_BYTES, arrays=False)
    code = start["code"]
    images = _Images(up_fd)
    linecache.cache[ANALYSIS_FILENAME] = (len(code), None, code.splitlines(True), ANALYSIS_FILENAME)
    namespace = {"__name__": "__analysis__", "show": images.show}
    status, error = "returned", None
    try:
        exec(compile(code, ANALYSIS_FILENAME, "exec"), namespace)
    except SystemExit:
        pass
    except BaseException as exc:
        status, error = "raised", _traceback(exc)
    try:
        images.figures()
    except Exception as exc:  # a figure that cannot be drawn is the code's problem, reported as such
        status, error = "raised", _traceback(exc)
    sys.stdout.flush()
    sys.stderr.flush()
    protocol.send(up_fd, {"op": "exit", "status": status, "error": error})


def _traceback(exc: BaseException) -> str:
    return program_traceback(exc, ANALYSIS_FILENAME)
