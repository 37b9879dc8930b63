"""The layers that confine a policy program's process, the probe that finds which ones this machine
offers, and the code that applies them in a freshly forked child before any program byte runs.

Order matters: the child leaves its session and joins its cgroup, enters new namespaces, lowers its
rlimits, changes its root to a view of only what it may read, drops to an unprivileged uid (its own,
from a pool, where there is one), forbids new privileges, applies Landlock, closes every file
descriptor but its channel, and installs the seccomp filter last. A planned layer that fails makes the
child exit before the program runs (fail closed). The PID namespace is made by the zygote, which forks
each child into a fresh one (see zygote.py): a child can name no process but itself.
"""

from __future__ import annotations

import ctypes
import os
import resource
import signal
import sys
import sysconfig
from dataclasses import dataclass, field
from pathlib import Path

from sandbox import filesystem, landlock, seccomp, uids

CLONE_NEWUSER, CLONE_NEWNET, CLONE_NEWIPC = 0x10000000, 0x40000000, 0x08000000
CLONE_NEWPID, CLONE_NEWNS = 0x20000000, 0x00020000
PR_SET_PDEATHSIG, PR_SET_NO_NEW_PRIVS, PR_SET_DUMPABLE = 1, 38, 4
NOBODY = 65534
CGROUP_V1 = Path("/sys/fs/cgroup")
JAIL_SETUP_FAILED = 71  # the child's exit status when a layer could not be applied

# Every layer, strongest set first in documentation order.
LAYERS = ("session", "rlimits", "fds", "netns", "ipcns", "pidns", "mountns", "userns", "uid", "uid_pool", "cgroup",
          "no_new_privs", "landlock", "seccomp")
# What a non-root container with Docker's default seccomp profile still offers.
DEFAULT_MINIMUM = ("session", "rlimits", "fds", "no_new_privs", "landlock", "seccomp")

_libc = ctypes.CDLL(None, use_errno=True)


class JailError(Exception):
    pass


@dataclass(frozen=True)
class Limits:
    address_space_mib: int = 2048  # beyond what the zygote has already mapped
    cpu_seconds: int = 120
    open_files: int = 64
    tasks: int = 32  # processes and threads (cgroup pids.max)
    memory_mib: int = 2048  # cgroup memory limit


@dataclass
class Layer:
    name: str
    available: bool
    detail: str = ""


@dataclass
class Plan:
    """The layers this machine offers, decided once by the zygote's probe."""

    layers: dict[str, Layer] = field(default_factory=dict)
    landlock_abi: int = 0
    seccomp_arch: str | None = None
    cgroup_root: dict[str, Path] = field(default_factory=dict)  # controller -> encore's cgroup directory
    uid_pool: "uids.UidPool | None" = None

    @property
    def profile(self) -> list[str]:
        return [name for name in LAYERS if self.layers.get(name) and self.layers[name].available]

    def describe(self) -> str:
        return "+".join(self.profile)


def missing_from(profile: list[str], minimum: list[str] | tuple[str, ...]) -> list[str]:
    return [layer for layer in minimum if layer not in profile]


@dataclass(frozen=True)
class SealedVerdict:
    """Whether a jail profile may run sealed episodes: the one rule the worker enforces and doctor and
    the dashboard report. Met (no layer of the minimum missing), weaker but allowed by the operator, or refused."""

    missing: tuple[str, ...]
    weaker_allowed: bool

    @property
    def state(self) -> str:
        return "met" if not self.missing else "weaker allowed" if self.weaker_allowed else "refused"

    @property
    def runs_sealed(self) -> bool:
        return self.state != "refused"

    def sentence(self) -> str:
        lacks = ", ".join(self.missing)
        return {"met": "met: sealed evaluation runs here",
                "weaker allowed": f"lacks {lacks}; allowed by ENCORE_JAIL_ALLOW_WEAKER",
                "refused": f"lacks {lacks}: sealed evaluation is refused here (ENCORE_JAIL_ALLOW_WEAKER=true accepts "
                           "a weaker jail)"}[self.state]


def sealed_verdict(profile: list[str], minimum: list[str] | tuple[str, ...], allow_weaker: bool) -> SealedVerdict:
    return SealedVerdict(tuple(missing_from(profile, minimum)), bool(allow_weaker))


# --- the probe ------------------------------------------------------------------------------------
def probe() -> Plan:
    plan = Plan()
    root = os.geteuid() == 0
    add = lambda name, ok, detail="": plan.layers.__setitem__(name, Layer(name, ok, detail))  # noqa: E731
    add("session", True, "own session and process group; the parent kills the group")
    add("rlimits", True, "address space, CPU seconds, file size 0, open files, no core dumps")
    add("fds", True, "every descriptor closed but the channel, frame memory and output")
    ns_flags = CLONE_NEWNET | CLONE_NEWIPC | (0 if root else CLONE_NEWUSER)
    ns_ok, ns_detail = _in_child(lambda: _unshare(ns_flags))
    add("netns", ns_ok, "no network but a downed loopback" if ns_ok else ns_detail)
    add("ipcns", ns_ok, "private System V IPC and POSIX queues" if ns_ok else ns_detail)
    pid_ok, pid_detail = _in_child(_try_pid_namespace) if root else (False, "needs root")
    add("pidns", pid_ok, "each child alone in a PID namespace of its own (it is pid 1 and sees no other)"
        if pid_ok else pid_detail)
    fs_ok, fs_detail = _in_child(lambda: _try_filesystem_view(ns_flags)) if ns_ok else (False, ns_detail)
    add("mountns", fs_ok, "a private mount namespace whose root holds only the readable paths, read-only"
        if fs_ok else fs_detail)
    add("userns", ns_ok and not root, "unprivileged user namespace" if not root else "not needed as root")
    add("uid", root, f"runs as an unprivileged uid (its own from the pool, else nobody, {NOBODY})" if root
        else "the worker is not root: the program keeps its uid")
    pool = uids.UidPool.default() if root else None
    pool_ok, pool_detail = _in_child(lambda: _try_uid(pool.first)) if pool else (False, "needs root")
    add("uid_pool", pool_ok, f"a distinct uid per running child, from {pool.describe()}" if pool_ok else pool_detail)
    plan.uid_pool = pool if pool_ok else None
    plan.cgroup_root = _cgroup_dirs() if root else {}
    add("cgroup", bool(plan.cgroup_root), ", ".join(f"{k}: {v}" for k, v in plan.cgroup_root.items())
        or "no writable cgroup v1 pids and memory controllers")
    add("no_new_privs", True, "PR_SET_NO_NEW_PRIVS")
    plan.landlock_abi = landlock.abi_version()
    add("landlock", plan.landlock_abi > 0, landlock.describe(plan.landlock_abi))
    plan.seccomp_arch = seccomp.supported_arch()
    if plan.seccomp_arch:
        ok, detail = _in_child(lambda: seccomp.install(plan.seccomp_arch))
        add("seccomp", ok, f"allowlist for {plan.seccomp_arch}; calls naming a process only on itself; "
            "fcntl only on the descriptor (no F_SETOWN/F_SETSIG)" if ok else detail)
    else:
        add("seccomp", False, "no system-call table for this architecture")
    return plan


def _in_child(action) -> tuple[bool, str]:
    """Try something irreversible in a throwaway child; (worked, why not)."""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read_end)
        try:
            action()
            os._exit(0)
        except BaseException as exc:  # report and leave; this child must never return
            os.write(write_end, str(exc).encode()[:500])
            os._exit(1)
    os.close(write_end)
    detail = os.read(read_end, 500).decode(errors="replace")
    os.close(read_end)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status) == 0, detail


def _try_pid_namespace() -> None:
    """As the zygote does it, twice: each child is pid 1 of a namespace of its own."""
    own = os.open("/proc/self/ns/pid", os.O_RDONLY | os.O_CLOEXEC)
    for _ in range(2):
        unshare_pid_namespace()
        try:
            pid = os.fork()
            if pid == 0:
                os._exit(0 if os.getpid() == 1 else 1)
        finally:
            enter_pid_namespace(own)
        _, status = os.waitpid(pid, 0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise JailError("a child forked into a new PID namespace was not its pid 1")


def _try_filesystem_view(ns_flags: int) -> None:
    _unshare(ns_flags | CLONE_NEWNS)
    filesystem.confine([sysconfig.get_path("stdlib")], None)
    if os.path.exists("/etc/passwd"):
        raise JailError("the host's files are still visible after the change of root")


def _try_uid(uid: int) -> None:
    os.setgroups([])
    os.setresgid(uid, uid, uid)
    os.setresuid(uid, uid, uid)


def _cgroup_dirs() -> dict[str, Path]:
    dirs = {}
    for controller in ("pids", "memory"):
        base = CGROUP_V1 / controller
        if not (base / "cgroup.procs").exists():
            return {}
        try:
            (base / "encore").mkdir(exist_ok=True)
        except OSError:
            return {}
        dirs[controller] = base / "encore"
    return dirs


# --- cgroups, managed by the zygote ------------------------------------------------------------------
def oom_kills(paths: list[Path]) -> int:
    """How many processes the memory cgroup among `paths` has had killed for exceeding its limit."""
    for path in paths:
        try:
            for line in (path / "memory.oom_control").read_text().splitlines():
                if line.startswith("oom_kill "):
                    return int(line.split()[1])
        except (OSError, ValueError):
            continue
    return 0


def make_cgroup(plan: Plan, name: str, limits: Limits) -> list[Path]:
    if "cgroup" not in plan.profile:
        return []
    made = []
    for controller, parent in plan.cgroup_root.items():
        path = parent / name
        path.mkdir(exist_ok=True)
        made.append(path)
    (plan.cgroup_root["pids"] / name / "pids.max").write_text(str(limits.tasks))
    (plan.cgroup_root["memory"] / name / "memory.limit_in_bytes").write_text(str(limits.memory_mib << 20))
    return made


def remove_cgroup(paths: list[Path]) -> None:
    for path in paths:
        try:
            path.rmdir()
        except OSError:
            pass


# --- entering the jail, in the child -----------------------------------------------------------------
def enter(plan: Plan, limits: Limits, keep_fds: list[int], cgroups: list[Path], readable: list[str],
          workspace: str | None = None, uid: int = NOBODY, seccomp_filter: bytes | None = None) -> None:
    """Apply every planned layer. A policy program reads no file at all; analysis code reads `readable`
    and its workspace (the packs), which becomes its working directory, and its opens may neither write
    nor create, Landlock deciding where. `uid` is the child's own, from the pool, where there is one;
    `seccomp_filter`, its filter as prepared_seccomp_filter made it, where that could be done beforehand."""
    profile = set(plan.profile)
    _prctl(PR_SET_PDEATHSIG, signal.SIGKILL)  # if its parent (the zygote) dies, so does it
    os.setsid()
    readable = [*readable, workspace] if workspace else []
    for path in cgroups:
        (path / "cgroup.procs").write_text(str(os.getpid()))
    if "netns" in profile:
        _unshare(CLONE_NEWNET | CLONE_NEWIPC | (CLONE_NEWNS if "mountns" in profile else 0)
                 | (CLONE_NEWUSER if "userns" in profile else 0))
    _apply_rlimits(limits)
    if "mountns" in profile:
        filesystem.confine(readable, workspace)
    os.chdir(workspace or "/")
    if "uid" in profile:
        os.setgroups([])
        os.setresgid(uid, uid, uid)
        os.setresuid(uid, uid, uid)
        _prctl(PR_SET_PDEATHSIG, signal.SIGKILL)  # changing the uid cleared it
    _prctl(PR_SET_DUMPABLE, 0)  # nobody else of this uid may ptrace or read its memory
    _prctl(PR_SET_NO_NEW_PRIVS, 1)
    if "landlock" in profile:
        landlock.restrict(readable, plan.landlock_abi)
    _close_all_but(keep_fds)
    if "seccomp" in profile:
        seccomp.install(plan.seccomp_arch, read_only_files=workspace is not None, own_pid=os.getpid(),
                        packed=seccomp_filter)


def prepared_seccomp_filter(plan: Plan, analysis: bool) -> bytes | None:
    """The children's seccomp filter, packed once, where it can be: it names the child's own pid, which is
    known beforehand only in a PID namespace of its own (1)."""
    if "seccomp" not in plan.profile or "pidns" not in plan.profile:
        return None
    return seccomp.pack(seccomp.assemble(plan.seccomp_arch, read_only_files=analysis, own_pid=1))


def readable_paths(package_dirs: list[str]) -> list[str]:
    """What analysis code may read besides its packs: the interpreter's own standard library (the base
    installation's, not a virtual environment's, whose lib directory holds all of site-packages) and
    the packages it may import. Not the simulators, their assets, or this project."""
    base = {"installed_base": sys.base_prefix, "installed_platbase": sys.base_exec_prefix,
            "base": sys.base_prefix, "platbase": sys.base_exec_prefix}
    paths = {sysconfig.get_path("stdlib", vars=base), sysconfig.get_path("platstdlib", vars=base), *package_dirs}
    paths = {path for p in paths if p and os.path.exists(p) for path in (p, os.path.realpath(p))}
    paths = sorted(paths)  # each by its name and its real one: a library that resolves a link finds itself
    return [p for p in paths if not any(p.startswith(other + os.sep) for other in paths)]  # no nested ones


def _apply_rlimits(limits: Limits) -> None:
    mapped = _mapped_bytes()
    for which, value in (
        (resource.RLIMIT_CORE, 0),
        (resource.RLIMIT_FSIZE, 0),
        (resource.RLIMIT_NOFILE, limits.open_files),
        (resource.RLIMIT_AS, mapped + (limits.address_space_mib << 20)),
    ):
        resource.setrlimit(which, (value, value))
    resource.setrlimit(resource.RLIMIT_CPU, (limits.cpu_seconds, limits.cpu_seconds + 2))  # SIGXCPU, then SIGKILL
    if os.geteuid() != 0:
        resource.setrlimit(resource.RLIMIT_NPROC, (limits.tasks, limits.tasks))


def _mapped_bytes() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")


def _close_all_but(keep: list[int]) -> None:
    low = 0
    for fd in sorted(set(keep)):
        os.closerange(low, fd)
        low = fd + 1
    os.closerange(low, 1 << 20)


def unshare_pid_namespace() -> None:
    """The caller's next child is the first process, pid 1, of a new PID namespace."""
    _unshare(CLONE_NEWPID)


def enter_pid_namespace(fd: int) -> None:
    """The caller's next children go into the PID namespace `fd` names (its own: then it can unshare again)."""
    if _libc.setns(fd, CLONE_NEWPID) != 0:
        raise OSError(ctypes.get_errno(), "setns(CLONE_NEWPID)")


def _unshare(flags: int) -> None:
    uid, gid = os.geteuid(), os.getegid()
    if _libc.unshare(flags) != 0:
        raise OSError(ctypes.get_errno(), f"unshare({flags:#x})")
    if flags & CLONE_NEWUSER:
        _map_own_ids(uid, gid)


def _map_own_ids(uid: int, gid: int) -> None:
    """Map the worker's uid and gid to themselves in the child's new user namespace. Unmapped, the child
    is the overflow uid there and can create nothing, not even its filesystem view's mount points
    (EOVERFLOW: mountns failed in every non-root container). A process that dropped root is not dumpable,
    so its /proc/self is root's and it cannot write the maps: it goes on unmapped, without mountns."""
    try:
        for name, text in (("setgroups", "deny"), ("uid_map", f"{uid} {uid} 1"), ("gid_map", f"{gid} {gid} 1")):
            with open(f"/proc/self/{name}", "w") as file:
                file.write(text)
    except OSError:
        pass


def _prctl(option: int, value: int) -> None:
    if _libc.prctl(option, value, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), f"prctl({option})")
