"""The zygote: a clean process, one per worker, that imports what programs may use and forks one
jailed child per episode. It holds no simulator and no database handle, and its environment is scrubbed.

Control channel (a SEQPACKET socket to the worker), msgpack messages:
  worker -> zygote  {"op": "spawn", "limits": {...}} with descriptors [down, up, output, frames]
                    {"op": "kill", "pid": P}
  zygote -> worker  {"op": "ready", "profile": [...], "layers": [...]}, {"op": "spawned", "pid": P},
                    {"op": "exited", "pid": P, "status": S}   (S as os.waitstatus_to_exitcode)
"""

from __future__ import annotations

import ctypes
import fcntl
import io
import os
import random
import select
import signal
import socket
import sys

import msgpack

from sandbox import jail, policy

MAX_CONTROL_BYTES = 1 << 16
PR_SET_PDEATHSIG = 1


def _send(control: socket.socket, message: dict) -> None:
    control.send(msgpack.packb(message))


class Zygote:
    def __init__(self, control: socket.socket, plan: jail.Plan | None = None, role: str = "programs"):
        self.control, self.role = control, role
        self.children: dict[int, tuple[int, list]] = {}  # pidfd -> (pid, cgroups)
        self.spawned = 0
        loaded = policy.preload(analysis=role == "analysis")
        import numpy as np  # noqa: F401  (loaded by preload; named here for the reseeding below)

        self.np = np
        self.readable = jail.readable_paths(policy.package_dirs(loaded))
        self.plan = plan or jail.probe()

    def serve(self) -> None:
        layers = [vars(layer) for layer in self.plan.layers.values()]
        _send(self.control, {"op": "ready", "profile": self.plan.profile, "layers": layers})
        while True:
            ready, _, _ = select.select([self.control, *self.children], [], [])
            for source in ready:
                if source is self.control:
                    if not self._on_request():
                        self._shutdown()
                        return
                else:
                    self._on_exit(source)

    def _on_request(self) -> bool:
        data, fds, _flags, _addr = socket.recv_fds(self.control, MAX_CONTROL_BYTES, 8)
        if not data:
            return False
        message = msgpack.unpackb(data)
        if message["op"] == "spawn":
            try:
                pid = self._spawn(jail.Limits(**message.get("limits", {})), fds, message.get("workspace"))
            except Exception as exc:  # e.g. a cgroup that cannot be made: no child, and say why
                for fd in fds:
                    os.close(fd)
                _send(self.control, {"op": "spawned", "pid": None, "error": f"{type(exc).__name__}: {exc}"})
            else:
                _send(self.control, {"op": "spawned", "pid": pid})
        elif message["op"] == "kill":
            self._kill(message["pid"])
        return True

    def _spawn(self, limits: jail.Limits, fds: list[int], workspace: str | None) -> int:
        down, up, output, frames = fds
        if (workspace is not None) != (self.role == "analysis"):
            raise ValueError(f"this zygote runs {self.role} only")
        if workspace is not None and not os.path.isdir(workspace):
            raise ValueError("the workspace is not a directory")
        self.spawned += 1
        cgroups = jail.make_cgroup(self.plan, f"z{os.getpid()}-{self.spawned}", limits)
        pid = os.fork()
        if pid == 0:
            self._become_program(limits, down, up, output, frames, cgroups, workspace)
        for fd in fds:
            os.close(fd)
        self.children[os.pidfd_open(pid)] = (pid, cgroups)
        return pid

    def _become_program(self, limits, down, up, output, frames, cgroups, workspace) -> None:
        """In the forked child: never returns. With a workspace it runs analysis code, else a program."""
        try:
            self.control.close()
            for pidfd in self.children:
                os.close(pidfd)
            # Lift the channel above the standard descriptors before the output takes over 1 and 2.
            down, up, output, frames = (fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (down, up, output, frames))
            os.dup2(output, 1)
            os.dup2(output, 2)
            os.close(output)
            sys.stdout, sys.stderr = _text_stream(1), _text_stream(2)
            random.seed(0)  # every child starts from the same state, on any worker
            self.np.random.seed(0)
            jail.enter(self.plan, limits, [1, 2, down, up, frames], cgroups, self.readable, workspace)
        except BaseException as exc:
            os.write(2, f"jail setup failed: {exc}\n".encode())
            os._exit(jail.JAIL_SETUP_FAILED)
        try:
            if workspace:  # preloaded by an analysis zygote: importing it opens no file
                from sandbox.analysis import main
            else:
                from sandbox.child import main
            main(down, up, frames)
        finally:
            os._exit(0)

    def _kill(self, pid: int) -> None:
        if any(p == pid for p, _ in self.children.values()):
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def _on_exit(self, pidfd: int) -> None:
        pid, cgroups = self.children.pop(pidfd)
        os.close(pidfd)
        _, status = os.waitpid(pid, 0)
        jail.remove_cgroup(cgroups)
        _send(self.control, {"op": "exited", "pid": pid, "status": os.waitstatus_to_exitcode(status)})

    def _shutdown(self) -> None:
        for pidfd, (pid, cgroups) in list(self.children.items()):
            self._kill(pid)
            os.waitpid(pid, 0)
            jail.remove_cgroup(cgroups)


def _text_stream(fd: int) -> io.TextIOWrapper:
    return io.TextIOWrapper(io.FileIO(fd, "w", closefd=False), encoding="utf-8", errors="backslashreplace",
                            line_buffering=True)


def main(control_fd: int, role: str = "programs") -> None:
    ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)  # die with the worker
    control = socket.socket(fileno=control_fd)
    Zygote(control, role=role).serve()
    sys.exit(0)
