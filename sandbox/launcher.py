"""Starts a program's process and tears it down: a fresh interpreter, its own session and process
group, a scrubbed environment, an empty working directory, and only the channel's file descriptors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

ROOT = str(Path(__file__).resolve().parent.parent)
OUTPUT_LIMIT_BYTES = 64 * 1024

# The sandbox package is put on the path to start the runtime and taken off before the program runs.
BOOTSTRAP = (
    "import sys\n"
    f"sys.path.insert(0, {ROOT!r})\n"
    "from sandbox import child\n"
    f"sys.path.remove({ROOT!r})\n"
    "child.main(int(sys.argv[1]), int(sys.argv[2]))\n"
)

THREAD_PINS = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")}


class OutputCollector:
    """Drains the program's stdout and stderr, keeping the first OUTPUT_LIMIT_BYTES."""

    def __init__(self, fd: int, limit: int = OUTPUT_LIMIT_BYTES):
        self._fd, self._limit = fd, limit
        self._kept = bytearray()
        self.total_bytes = 0
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        with os.fdopen(self._fd, "rb", buffering=0) as pipe:
            while chunk := pipe.read(65536):
                self.total_bytes += len(chunk)
                room = self._limit - len(self._kept)
                if room > 0:
                    self._kept += chunk[:room]

    def text(self, timeout: float = 2.0) -> str:
        self._thread.join(timeout)
        text = self._kept.decode("utf-8", errors="replace")
        if self.total_bytes > self._limit:
            text += f"\n[output truncated: {self.total_bytes} bytes printed, first {self._limit} kept]\n"
        return text


@dataclass
class ProgramProcess:
    process: subprocess.Popen
    down_fd: int  # the worker writes replies here
    up_fd: int  # the worker reads requests here
    output: OutputCollector
    workdir: tempfile.TemporaryDirectory
    _closed: bool = field(default=False, repr=False)

    @property
    def pid(self) -> int:
        return self.process.pid

    def kill(self) -> int:
        """Kill the whole process group; returns the exit status (negative: the signal)."""
        if not self._closed:
            self._closed = True
            try:
                os.killpg(self.process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.process.wait()
            for fd in (self.down_fd, self.up_fd):
                os.close(fd)
            self.workdir.cleanup()
        return self.process.returncode


def start(python: str = sys.executable) -> ProgramProcess:
    down_r, down_w = os.pipe()
    up_r, up_w = os.pipe()
    out_r, out_w = os.pipe()
    workdir = tempfile.TemporaryDirectory(prefix="encore-program-")
    env = {"PATH": "/usr/bin:/bin", "HOME": workdir.name, "LANG": "C.UTF-8", "PYTHONHASHSEED": "0", **THREAD_PINS}
    try:
        process = subprocess.Popen(
            [python, "-I", "-c", BOOTSTRAP, str(down_r), str(up_w)],
            pass_fds=(down_r, up_w),
            stdin=subprocess.DEVNULL,
            stdout=out_w,
            stderr=out_w,
            cwd=workdir.name,
            env=env,
            start_new_session=True,
        )
    finally:
        for fd in (down_r, up_w, out_w):
            os.close(fd)
    return ProgramProcess(process, down_w, up_r, OutputCollector(out_r), workdir)
