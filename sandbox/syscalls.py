"""System-call numbers for the seccomp filter, by architecture (from the kernel's uapi headers:
asm/unistd_64.h on x86_64, asm-generic/unistd.h on aarch64, where `newfstatat` is `fstatat`)."""

X86_64 = {
    "accept": 43, "accept4": 288, "getdents64": 217, "readlink": 89, "readlinkat": 267, "chdir": 80,
    "fchdir": 81, "acct": 163, "add_key": 248, "arch_prctl": 158, "bind": 49, "bpf": 321,
    "brk": 12, "chmod": 90, "chown": 92, "chroot": 161, "clock_getres": 229, "clock_gettime": 228,
    "clock_nanosleep": 230, "clone": 56, "clone3": 435, "close": 3, "connect": 42, "creat": 85,
    "delete_module": 176, "execve": 59, "execveat": 322, "exit": 60, "exit_group": 231, "fanotify_init": 300,
    "fchmod": 91, "fchmodat": 268, "fchown": 93, "fchownat": 260, "fcntl": 72, "finit_module": 313,
    "fork": 57, "fstat": 5, "ftruncate": 77, "futex": 202, "get_robust_list": 274, "getcwd": 79,
    "getegid": 108, "geteuid": 107, "getgid": 104, "getpid": 39, "getppid": 110, "getrandom": 318,
    "getresgid": 120, "getresuid": 118, "getrlimit": 97, "getrusage": 98, "gettid": 186, "gettimeofday": 96,
    "getuid": 102, "init_module": 175, "inotify_init": 253, "inotify_init1": 294, "io_uring_enter": 426,
    "io_uring_register": 427, "io_uring_setup": 425, "ioperm": 173, "iopl": 172, "kexec_file_load": 320,
    "kexec_load": 246, "keyctl": 250, "kill": 62, "lchown": 94, "link": 86, "linkat": 265, "listen": 50,
    "lookup_dcookie": 212, "lseek": 8, "madvise": 28, "mbind": 237, "get_mempolicy": 239, "set_mempolicy": 238, "membarrier": 324, "memfd_create": 319,
    "memfd_secret": 447, "migrate_pages": 256, "mkdir": 83, "mkdirat": 258, "mknod": 133, "mknodat": 259,
    "mmap": 9, "mount": 165, "move_pages": 279, "mprotect": 10, "mremap": 25, "munmap": 11,
    "name_to_handle_at": 303, "nanosleep": 35, "newfstatat": 262, "open": 2, "open_by_handle_at": 304,
    "openat": 257, "openat2": 437, "perf_event_open": 298, "personality": 135, "pidfd_getfd": 438,
    "pidfd_open": 434, "pidfd_send_signal": 424, "pivot_root": 155, "poll": 7, "ppoll": 271, "pread64": 17,
    "prlimit64": 302, "process_vm_readv": 310, "process_vm_writev": 311, "pselect6": 270, "ptrace": 101,
    "quotactl": 179, "read": 0, "readv": 19, "reboot": 169, "recvfrom": 45, "recvmmsg": 299, "recvmsg": 47,
    "rename": 82, "renameat": 264, "renameat2": 316, "request_key": 249, "restart_syscall": 219, "rmdir": 84,
    "rseq": 334, "rt_sigaction": 13, "rt_sigprocmask": 14, "rt_sigreturn": 15, "sched_getaffinity": 204,
    "sched_yield": 24, "select": 23, "sendmmsg": 307, "sendmsg": 46, "sendto": 44, "set_robust_list": 273,
    "set_tid_address": 218, "setdomainname": 171, "setgid": 106, "setgroups": 116, "sethostname": 170,
    "setns": 308, "setregid": 114, "setresgid": 119, "setresuid": 117, "setreuid": 113, "setuid": 105,
    "sigaltstack": 131, "socket": 41, "socketpair": 53, "statx": 332, "swapoff": 168, "swapon": 167,
    "symlink": 88, "symlinkat": 266, "sysinfo": 99, "tgkill": 234, "tkill": 200, "truncate": 76,
    "umount2": 166, "uname": 63, "unlink": 87, "unlinkat": 263, "unshare": 272, "userfaultfd": 323,
    "vfork": 58, "write": 1, "writev": 20,
}
AARCH64 = {
    "accept": 202, "accept4": 242, "getdents64": 61, "readlinkat": 78, "chdir": 49, "fchdir": 50, "acct": 89, "add_key": 217, "bind": 200, "bpf": 280, "brk": 214,
    "chroot": 51, "clock_getres": 114, "clock_gettime": 113, "clock_nanosleep": 115, "clone": 220,
    "clone3": 435, "close": 57, "connect": 203, "delete_module": 106, "execve": 221, "execveat": 281,
    "exit": 93, "exit_group": 94, "fanotify_init": 262, "fchmod": 52, "fchmodat": 53, "fchown": 55,
    "fchownat": 54, "fcntl": 25, "finit_module": 273, "fstat": 80, "ftruncate": 46, "futex": 98,
    "get_robust_list": 100, "getcwd": 17, "getegid": 177, "geteuid": 175, "getgid": 176, "getpid": 172,
    "getppid": 173, "getrandom": 278, "getresgid": 150, "getresuid": 148, "getrlimit": 163, "getrusage": 165,
    "gettid": 178, "gettimeofday": 169, "getuid": 174, "init_module": 105, "inotify_init1": 26,
    "io_uring_enter": 426, "io_uring_register": 427, "io_uring_setup": 425, "kexec_file_load": 294,
    "kexec_load": 104, "keyctl": 219, "kill": 129, "linkat": 37, "listen": 201, "lookup_dcookie": 18,
    "lseek": 62, "madvise": 233, "mbind": 235, "newfstatat": 79, "get_mempolicy": 236, "set_mempolicy": 237, "membarrier": 283, "memfd_create": 279, "memfd_secret": 447,
    "migrate_pages": 238, "mkdirat": 34, "mknodat": 33, "mmap": 222, "mount": 40, "move_pages": 239,
    "mprotect": 226, "mremap": 216, "munmap": 215, "name_to_handle_at": 264, "nanosleep": 101,
    "open_by_handle_at": 265, "openat": 56, "openat2": 437, "perf_event_open": 241, "personality": 92,
    "pidfd_getfd": 438, "pidfd_open": 434, "pidfd_send_signal": 424, "pivot_root": 41, "ppoll": 73,
    "pread64": 67, "prlimit64": 261, "process_vm_readv": 270, "process_vm_writev": 271, "pselect6": 72,
    "ptrace": 117, "quotactl": 60, "read": 63, "readv": 65, "reboot": 142, "recvfrom": 207, "recvmmsg": 243,
    "recvmsg": 212, "renameat": 38, "renameat2": 276, "request_key": 218, "restart_syscall": 128, "rseq": 293,
    "rt_sigaction": 134, "rt_sigprocmask": 135, "rt_sigreturn": 139, "sched_getaffinity": 123,
    "sched_yield": 124, "sendmmsg": 269, "sendmsg": 211, "sendto": 206, "set_robust_list": 99,
    "set_tid_address": 96, "setdomainname": 162, "setgid": 144, "setgroups": 159, "sethostname": 161,
    "setns": 268, "setregid": 143, "setresgid": 149, "setresuid": 147, "setreuid": 145, "setuid": 146,
    "sigaltstack": 132, "socket": 198, "socketpair": 199, "statx": 291, "swapoff": 225, "swapon": 224,
    "symlinkat": 36, "sysinfo": 179, "tgkill": 131, "tkill": 130, "truncate": 45, "umount2": 39, "uname": 160,
    "unlinkat": 35, "unshare": 97, "userfaultfd": 282, "write": 64, "writev": 66,
}

# What a policy program's process may do once its filter is installed: compute, allocate memory, use
# the file descriptors it already holds (the channel, the frame memory, its output), sleep, make threads.
ALLOWED = frozenset("""
read write readv writev pread64 close fstat newfstatat statx lseek mmap mprotect munmap mremap madvise brk
rt_sigaction rt_sigprocmask rt_sigreturn sigaltstack poll ppoll select pselect6 nanosleep clock_nanosleep
clock_gettime clock_getres gettimeofday getpid gettid getppid getuid geteuid getgid getegid getresuid getresgid
getrandom futex set_robust_list rseq sched_yield getrusage sysinfo uname
getrlimit getcwd exit exit_group restart_syscall arch_prctl set_tid_address membarrier
mbind get_mempolicy set_mempolicy
""".split())

# Allowed only when they name the calling process itself (pid 0, or its own pid).
SELF_ONLY = frozenset({"prlimit64", "sched_getaffinity", "get_robust_list"})

# fcntl commands on the descriptor itself: F_DUPFD, F_GETFD, F_SETFD, F_GETFL, F_SETFL, F_DUPFD_CLOEXEC,
# F_GETPIPE_SZ, F_GET_SEALS. Not F_SETOWN/F_SETOWN_EX/F_SETSIG (signals to another process), nor locks.
FCNTL_COMMANDS = frozenset({0, 1, 2, 3, 4, 1030, 1032, 1034})

# Attempts at these kill the process (SIGSYS), so that trying is visible in the episode's outcome:
# opening files, sockets, new processes or programs, other processes, the kernel's own state.
FORBIDDEN = frozenset("""
open openat openat2 creat socket socketpair connect bind listen accept accept4 sendto recvfrom sendmsg recvmsg
sendmmsg recvmmsg execve execveat fork vfork ptrace process_vm_readv process_vm_writev kill tkill tgkill mount umount2
chroot pivot_root unshare setns init_module finit_module delete_module kexec_load kexec_file_load bpf perf_event_open
userfaultfd memfd_create memfd_secret mknod mknodat link linkat symlink symlinkat unlink unlinkat rename renameat
renameat2 mkdir mkdirat rmdir chmod fchmod fchmodat chown fchown lchown fchownat truncate ftruncate setuid setgid
setreuid setregid setresuid setresgid setgroups keyctl add_key request_key io_uring_setup io_uring_enter
io_uring_register pidfd_open pidfd_send_signal pidfd_getfd name_to_handle_at open_by_handle_at inotify_init
inotify_init1 fanotify_init personality quotactl acct swapon swapoff reboot sethostname setdomainname
iopl ioperm migrate_pages move_pages lookup_dcookie
""".split())

TABLES = {"x86_64": X86_64, "aarch64": AARCH64}
AUDIT_ARCH = {"x86_64": 0xC000003E, "aarch64": 0xC00000B7}
