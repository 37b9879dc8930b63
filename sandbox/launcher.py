"""The worker's handle on the jail: it starts the zygote, asks it for one jailed child per episode,
and tears the child down (the whole process group) when the episode ends."""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import msgpack

from sandbox import jail, policy
from sandbox.frames import FrameWriter

ROOT = str(Path(__file__).resolve().parent.parent)
OUTPUT_LIMIT_BYTES = 64 * 1024
READY_TIMEOUT_SECONDS = 120.0
EXIT_TIMEOUT_SECONDS = 10.0

# The sandbox package is put on the path to start the zygote, and taken off again once it has imported
# what its children need (zygote.py).
BOOTSTRAP = (
    "import sys\n"
    f"sys.path.insert(0, {ROOT!r})\n"
    "from sandbox import zygote\n"
    "zygote.main(int(sys.argv[1]), sys.argv[2])\n"
)
ENVIRONMENT = {
    "PATH": "/usr/bin:/bin", "LANG": "C.UTF-8", "HOME": "/nonexistent", "PYTHONHASHSEED": "0",
    # glibc sizes its malloc arenas by reading /sys on a new thread's first allocation, unless told
    "MALLOC_ARENA_MAX": "2",
    # A child starts with no memory of its own, and a third of a numpy-heavy child's CPU went to page faults.
    # Its arrays fault in 2 MiB pages where the kernel offers transparent huge pages (hugetlb=1), and they
    # come from the heap and go back to it, to be reused without faulting again, up to the thresholds a
    # long-lived process reaches by itself (glibc raises them as it frees large blocks: 32 MiB, twice that):
    # a fresh process would map and unmap each large array anew until then.
    "GLIBC_TUNABLES": "glibc.malloc.hugetlb=1:glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=67108864",
    "MPLBACKEND": "Agg",  # analysis plots render to memory
    **policy.ONE_THREAD,
}


class JailUnavailable(Exception):
    """The zygote could not be started or stopped answering."""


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
    pid: int
    down_fd: int  # the worker writes replies here
    up_fd: int  # the worker reads requests here
    output: OutputCollector
    frames: FrameWriter
    zygote: "ZygoteClient"
    returncode: int | None = None
    exit: dict = field(default_factory=dict)  # the zygote's account: cpu_seconds, oom_killed
    _closed: bool = field(default=False, repr=False)

    def kill(self) -> int | None:
        """Kill the program's process group; returns its exit status (negative: the signal)."""
        if not self._closed:
            self._closed = True
            for kill in (os.killpg, os.kill):  # the group, and the process even before it made its group
                try:
                    kill(self.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
            self.exit = self.zygote.wait_exit(self.pid) or {}
            self.returncode = self.exit.get("status")
            for fd in (self.down_fd, self.up_fd):
                os.close(fd)
            self.frames.close()
        return self.returncode


class ZygoteClient:
    """A zygote of `role` "programs" (policy programs) or "analysis" (agents' analysis code)."""

    def __init__(self, python: str = sys.executable, role: str = "programs"):
        self.python, self.role = python, role
        self.process: subprocess.Popen | None = None
        self.control: socket.socket | None = None
        self.profile: list[str] = []
        self.layers: list[dict] = []
        self.readable: list[str] = []  # what its children may read (analysis code; programs read nothing)
        self._exited: dict[int, int] = {}

    def start(self) -> "ZygoteClient":
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        config = Path(tempfile.gettempdir()) / f"encore-mpl-{os.getuid()}"  # matplotlib's font cache
        config.mkdir(mode=0o700, exist_ok=True)
        self.process = subprocess.Popen([self.python, "-I", "-c", BOOTSTRAP, str(theirs.fileno()), self.role],
                                        pass_fds=[theirs.fileno()], env={**ENVIRONMENT, "MPLCONFIGDIR": str(config)},
                                        cwd="/",
                                        stdin=subprocess.DEVNULL, start_new_session=True)
        theirs.close()
        return self.attach(ours)

    def attach(self, control: socket.socket) -> "ZygoteClient":
        """Talk to a zygote over `control` (started by start(), or by other means)."""
        self.control = control
        ready = self._receive(time.monotonic() + READY_TIMEOUT_SECONDS)
        if ready.get("op") != "ready":
            raise JailUnavailable(f"zygote said {ready!r} instead of ready")
        self.profile, self.layers, self.readable = ready["profile"], ready["layers"], ready.get("readable", [])
        return self

    @property
    def alive(self) -> bool:
        return self.control is not None and (self.process is None or self.process.poll() is None)

    def ensure_running(self) -> "ZygoteClient":
        if not self.alive:
            self.close()
            self.start()
        return self

    def spawn(self, limits: jail.Limits, workspace: str | None = None) -> ProgramProcess:
        """A jailed child: a policy program's, or with a workspace directory, an analysis run's."""
        self.ensure_running()
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        out_r, out_w = os.pipe()
        frames = FrameWriter()
        try:
            request = {"op": "spawn", "limits": asdict(limits), "workspace": workspace}
            socket.send_fds(self.control, [msgpack.packb(request)],
                            [down_r, up_w, out_w, frames.fd])
            reply = self._receive(time.monotonic() + READY_TIMEOUT_SECONDS, want="spawned")
        except BaseException:
            for fd in (down_w, up_r, out_r):
                os.close(fd)
            frames.close()
            raise
        finally:
            for fd in (down_r, up_w, out_w):
                os.close(fd)
        if reply.get("pid") is None:
            for fd in (down_w, up_r, out_r):
                os.close(fd)
            frames.close()
            raise JailUnavailable(f"the zygote could not start a jailed child: {reply.get('error')}")
        return ProgramProcess(reply["pid"], down_w, up_r, OutputCollector(out_r), frames, self)

    def wait_exit(self, pid: int) -> dict | None:
        """The zygote's exit notice for `pid` (status, cpu_seconds, oom_killed), or None on silence."""
        deadline = time.monotonic() + EXIT_TIMEOUT_SECONDS
        while pid not in self._exited:
            try:
                self._receive(deadline, want="exited")
            except JailUnavailable:
                return None
        return self._exited.pop(pid)

    def _receive(self, deadline: float, want: str | None = None) -> dict:
        """The next message (exit notices are filed on the way); raises JailUnavailable on silence."""
        while True:
            timeout = deadline - time.monotonic()
            if timeout <= 0 or not self.control or not select.select([self.control], [], [], timeout)[0]:
                raise JailUnavailable("the zygote did not answer in time")
            data = self.control.recv(1 << 16)
            if not data:
                raise JailUnavailable("the zygote exited")
            message = msgpack.unpackb(data)
            if message.get("op") == "exited":
                self._exited[message["pid"]] = message
            if want is None or message.get("op") == want:
                return message

    def close(self) -> None:
        if self.control is not None:
            self.control.close()
            self.control = None
        if self.process is not None:
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
            self.process = None
