"""The zygote: a clean process, one per worker, that imports what programs may use and forks one
jailed child per episode. It holds no simulator and no database handle, and its environment is scrubbed.

Where the machine has PID namespaces, each child gets a fresh one and is its pid 1: the zygote makes
a namespace for its next child only (unshare), forks the child into it, and goes back to its own
(setns) so that the next unshare makes another. The child sees no process but itself.

Control channel (a SEQPACKET socket to the worker), msgpack messages:
  worker -> zygote  {"op": "spawn", "limits": {...}} with descriptors [down, up, output, frames]
                    {"op": "kill", "pid": P}
  zygote -> worker  {"op": "ready", "profile": [...], "layers": [...]}, {"op": "spawned", "pid": P},
                    {"op": "exited", "pid": P, "status": S, "cpu_seconds": C, "oom_killed": B}
                    (S as os.waitstatus_to_exitcode; B: its memory cgroup killed a process)
"""

from __future__ import annotations

import ctypes
import fcntl
import gc
import io
import os
import random
import select
import signal
import socket
import sys
from dataclasses import dataclass, field
from pathlib import Path

import msgpack

from sandbox import filesystem, jail, policy

MAX_CONTROL_BYTES = 1 << 16
PR_SET_PDEATHSIG = 1
PROJECT_ROOT = str(Path(__file__).resolve().parent.parent)


@dataclass
class Child:
    pid: int  # the program's process, as the worker (and the zygote) sees it
    cgroups: list = field(default_factory=list)
    uid_lock: int | None = None  # the descriptor holding the child's uid in the pool


def _send(control: socket.socket, message: dict) -> None:
    control.send(msgpack.packb(message))


class Zygote:
    def __init__(self, control: socket.socket, plan: jail.Plan | None = None, role: str = "programs"):
        self.control, self.role = control, role
        self.children: dict[int, Child] = {}  # pidfd -> child
        self.spawned = 0
        loaded = policy.preload(analysis=role == "analysis")
        import numpy as np  # noqa: F401  (loaded by preload; named here for the reseeding below)

        self.np = np
        sandbox_dir = os.path.dirname(os.path.abspath(jail.__file__))
        self.readable = jail.readable_paths([d for d in policy.package_dirs(loaded) if d != sandbox_dir])
        sys.path[:] = [p for p in sys.path if p != PROJECT_ROOT]  # everything needed is imported
        filesystem.prepare()
        self.plan = plan or jail.probe()
        self.own_pid_namespace = os.open("/proc/self/ns/pid", os.O_RDONLY | os.O_CLOEXEC)
        self.seccomp_filter = jail.prepared_seccomp_filter(self.plan, analysis=role == "analysis")

    def serve(self) -> None:
        layers = [vars(layer) for layer in self.plan.layers.values()]
        readable = self.readable if self.role == "analysis" else []  # a policy program opens no file
        _send(self.control, {"op": "ready", "profile": self.plan.profile, "layers": layers, "readable": readable})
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
                _send(self.control, {"op": "spawned", "pid": None, "error": f"{type(exc).__name__}: {exc}"})
            else:
                _send(self.control, {"op": "spawned", "pid": pid})
        elif message["op"] == "kill":
            self._kill(message["pid"])
        return True

    def _spawn(self, limits: jail.Limits, fds: list[int], workspace: str | None) -> int:
        if len(fds) != 4:
            raise ValueError("a spawn carries four descriptors")
        if (workspace is not None) != (self.role == "analysis"):
            raise ValueError(f"this zygote runs {self.role} only")
        if workspace is not None and not os.path.isdir(workspace):
            raise ValueError("the workspace is not a directory")
        self.spawned += 1
        child = Child(pid=0)
        try:
            child.cgroups = jail.make_cgroup(self.plan, f"z{os.getpid()}-{self.spawned}", limits)
            uid = jail.NOBODY
            if self.plan.uid_pool is not None:
                uid, child.uid_lock = self.plan.uid_pool.take()
            start = lambda: self._become_program(limits, fds, child.cgroups, workspace, uid)  # noqa: E731
            child.pid = self._fork_alone(start) if "pidns" in self.plan.profile else _fork(start)
        except BaseException:
            self._release(child)
            raise
        finally:
            for fd in fds:
                os.close(fd)
        self.children[os.pidfd_open(child.pid)] = child
        return child.pid

    def _fork_alone(self, start) -> int:
        """Fork the child as pid 1 of a PID namespace of its own. A process whose next child goes into a
        new namespace cannot make another until it is back in its own one."""
        jail.unshare_pid_namespace()
        pid = None
        try:
            pid = _fork(start)
            jail.enter_pid_namespace(self.own_pid_namespace)
        except BaseException:
            if pid is None:
                jail.enter_pid_namespace(self.own_pid_namespace)
            else:  # forked, but the zygote could not go back: no more namespaces, and no child kept
                _kill_quietly(pid)
                os.waitpid(pid, 0)
            raise
        return pid

    def _become_program(self, limits, fds, cgroups, workspace, uid) -> None:
        """In the forked child: never returns. With a workspace it runs analysis code, else a program."""
        try:
            self.control.close()
            os.close(self.own_pid_namespace)
            for pidfd in self.children:
                os.close(pidfd)
            # Lift the channel above the standard descriptors before the output takes over 1 and 2.
            down, up, output, frames = (fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in fds)
            os.dup2(output, 1)
            os.dup2(output, 2)
            os.close(output)
            sys.stdout, sys.stderr = _text_stream(1), _text_stream(2)
            random.seed(0)  # every child starts from the same state, on any worker
            self.np.random.seed(0)
            jail.enter(self.plan, limits, [1, 2, down, up, frames], cgroups, self.readable, workspace, uid,
                       self.seccomp_filter)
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
        for child in self.children.values():
            if child.pid == pid:
                _kill_quietly(child.pid, group=True)  # with whatever it started
                _kill_quietly(child.pid)  # before its setsid it leads no group

    def _on_exit(self, pidfd: int) -> None:
        child = self.children.pop(pidfd)
        os.close(pidfd)
        _, status, usage = os.wait4(child.pid, 0)
        oom_killed = jail.oom_kills(child.cgroups) > 0
        self._release(child)
        _send(self.control, {"op": "exited", "pid": child.pid, "status": os.waitstatus_to_exitcode(status),
                             "cpu_seconds": round(usage.ru_utime + usage.ru_stime, 3), "oom_killed": oom_killed})

    def _release(self, child: Child) -> None:
        jail.remove_cgroup(child.cgroups)
        if child.uid_lock is not None:
            os.close(child.uid_lock)  # the uid goes back to the pool
            child.uid_lock = None

    def _shutdown(self) -> None:
        for pidfd, child in list(self.children.items()):
            self._kill(child.pid)
            os.waitpid(child.pid, 0)
            self._release(child)


def _fork(start) -> int:
    # What the zygote holds is the child's too, shared until written: frozen, no collection in either
    # process walks it (writing to every object's header, so copying every page that holds one).
    gc.freeze()
    pid = os.fork()
    if pid == 0:
        start()  # never returns
    return pid


def _kill_quietly(pid: int, group: bool = False) -> None:
    try:
        (os.killpg if group else os.kill)(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _text_stream(fd: int) -> io.TextIOWrapper:
    return io.TextIOWrapper(io.FileIO(fd, "w", closefd=False), encoding="utf-8", errors="backslashreplace",
                            line_buffering=True)


def main(control_fd: int, role: str = "programs") -> None:
    ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)  # die with the worker
    control = socket.socket(fileno=control_fd)
    Zygote(control, role=role).serve()
    sys.exit(0)
