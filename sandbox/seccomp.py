"""A seccomp-BPF allowlist, assembled by hand (no libseccomp needed).

Allowed calls pass; `clone` passes only when it makes a thread (CLONE_THREAD); `clone3` answers ENOSYS
so that glibc falls back to `clone`; calls that name a process (prlimit64, sched_getaffinity,
get_robust_list) pass only for the caller itself; `fcntl` passes only for commands that act on the
descriptor itself (not F_SETOWN or F_SETSIG, which would aim signals at another process); forbidden
calls kill the process; anything else fails with EPERM.
"""

from __future__ import annotations

import ctypes
import errno
import platform
import struct

from sandbox.syscalls import ALLOWED, AUDIT_ARCH, FCNTL_COMMANDS, FORBIDDEN, SELF_ONLY, TABLES

# BPF opcodes
LD_W_ABS = 0x20
JEQ_K = 0x15
JGE_K = 0x35
JSET_K = 0x45
RET_K = 0x06

RET_KILL_PROCESS = 0x80000000
RET_ALLOW = 0x7FFF0000
RET_ERRNO = 0x00050000

OFFSET_NR, OFFSET_ARCH, OFFSET_ARG0 = 0, 4, 16
X32_SYSCALL_BIT = 0x40000000
CLONE_THREAD = 0x00010000
# open flags that write, create or truncate: O_WRONLY O_RDWR O_CREAT O_TRUNC O_APPEND
WRITING_OPEN_FLAGS = 0o1 | 0o2 | 0o100 | 0o1000 | 0o2000
READ_ONLY_EXTRAS = ("getdents64", "readlink", "readlinkat", "chdir", "fchdir")

PR_SET_NO_NEW_PRIVS = 38
PR_SET_SECCOMP = 22
SECCOMP_MODE_FILTER = 2
SOCK_FILTER = "HBBI"  # code, jt, jf, k: struct sock_filter with the native alignment (8 bytes)


class SockFilter(ctypes.Structure):
    _fields_ = [("code", ctypes.c_uint16), ("jt", ctypes.c_uint8), ("jf", ctypes.c_uint8), ("k", ctypes.c_uint32)]


class SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.POINTER(SockFilter))]


def supported_arch() -> str | None:
    arch = platform.machine()
    return arch if arch in TABLES else None


def assemble(arch: str, read_only_files: bool = False, own_pid: int = 0) -> list[tuple[int, int, int, int]]:
    """The filter program. With read_only_files, open/openat pass when they neither write nor create
    (Landlock then decides which paths); everything else is the same. `own_pid` is the caller's pid
    (as it sees it), which the self-only calls may name besides 0."""
    table = TABLES[arch]
    program = [
        (LD_W_ABS, 0, 0, OFFSET_ARCH),
        (JEQ_K, 1, 0, AUDIT_ARCH[arch]),
        (RET_K, 0, 0, RET_KILL_PROCESS),
        (LD_W_ABS, 0, 0, OFFSET_NR),
    ]
    if arch == "x86_64":  # the x32 ABI reuses numbers with a high bit: refuse it outright
        program += [(JGE_K, 0, 1, X32_SYSCALL_BIT), (RET_K, 0, 0, RET_KILL_PROCESS)]
    for name in sorted(ALLOWED | (set(READ_ONLY_EXTRAS) if read_only_files else set())):
        if name in table:
            program += [(JEQ_K, 0, 1, table[name]), (RET_K, 0, 0, RET_ALLOW)]
    if read_only_files:
        for name, flags_arg in (("openat", 2), ("open", 1)):
            if name in table:
                program += [
                    (JEQ_K, 0, 4, table[name]),
                    (LD_W_ABS, 0, 0, OFFSET_ARG0 + 8 * flags_arg),
                    (JSET_K, 1, 0, WRITING_OPEN_FLAGS),
                    (RET_K, 0, 0, RET_ALLOW),
                    (RET_K, 0, 0, RET_KILL_PROCESS),
                ]
    for name in sorted(SELF_ONLY):
        if name in table:
            program += [
                (JEQ_K, 0, 5, table[name]),
                (LD_W_ABS, 0, 0, OFFSET_ARG0),  # the pid (an int: the low 32 bits are what the kernel reads)
                (JEQ_K, 2, 0, 0),
                (JEQ_K, 1, 0, own_pid),
                (RET_K, 0, 0, RET_ERRNO | errno.EPERM),
                (RET_K, 0, 0, RET_ALLOW),
            ]
    commands = sorted(FCNTL_COMMANDS)
    program += [(JEQ_K, 0, len(commands) + 3, table["fcntl"]), (LD_W_ABS, 0, 0, OFFSET_ARG0 + 8)]
    program += [(JEQ_K, len(commands) - i, 0, command) for i, command in enumerate(commands)]
    program += [(RET_K, 0, 0, RET_ERRNO | errno.EPERM), (RET_K, 0, 0, RET_ALLOW)]
    program += [(JEQ_K, 0, 1, table["clone3"]), (RET_K, 0, 0, RET_ERRNO | errno.ENOSYS)]
    program += [
        (JEQ_K, 0, 4, table["clone"]),
        (LD_W_ABS, 0, 0, OFFSET_ARG0),  # low 32 bits of the flags (little-endian)
        (JSET_K, 0, 1, CLONE_THREAD),
        (RET_K, 0, 0, RET_ALLOW),
        (RET_K, 0, 0, RET_KILL_PROCESS),
    ]
    for name in sorted(FORBIDDEN):
        if name in table:
            program += [(JEQ_K, 0, 1, table[name]), (RET_K, 0, 0, RET_KILL_PROCESS)]
    program.append((RET_K, 0, 0, RET_ERRNO | errno.EPERM))
    return program


def pack(instructions: list[tuple[int, int, int, int]]) -> bytes:
    """The program as the kernel reads it: an array of struct sock_filter."""
    return b"".join(struct.pack(SOCK_FILTER, *instruction) for instruction in instructions)


def install(arch: str, read_only_files: bool = False, own_pid: int = 0, packed: bytes | None = None) -> None:
    """Install the filter on the calling thread (and so on every thread it creates). Irreversible.
    `packed`: the same program assembled and packed beforehand (a zygote does it once for its children)."""
    packed = packed or pack(assemble(arch, read_only_files, own_pid))
    buffer = ctypes.create_string_buffer(packed, len(packed))
    program = SockFprog(len(packed) // struct.calcsize(SOCK_FILTER), ctypes.cast(buffer, ctypes.POINTER(SockFilter)))
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS)")
    if libc.prctl(PR_SET_SECCOMP, SECCOMP_MODE_FILTER, ctypes.byref(program), 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_SECCOMP)")


def packed_size(arch: str) -> int:
    return len(pack(assemble(arch)))
