"""Escape attempts: real policy programs, through the worker's episode runner, under the real jail.

Every program passes the static check (it reaches `os`, `ctypes` and `pickle` through numpy's own
attributes, as arbitrary code can), so what stops it is the operating system. Each test checks the
classified outcome, that the host is unaffected (canary untouched, listener silent, no process left),
and that the worker then runs an ordinary episode normally.
"""

from __future__ import annotations

import os
import socket
import textwrap
import threading
import time
from pathlib import Path

import pytest

import metaworld
from sandbox.static_check import check
from tests.conftest import episode_spec

OS = "np.lib.npyio.os"
CTYPES = "np.ctypeslib.ctypes"
LIBC = f"{CTYPES}.CDLL(None, use_errno=True)"
SECRET = "sk-ant-escape-test-secret"
VIOLATION = {"jail_violation"}


class Listener:
    """A TCP and a UDP listener on loopback that record whether anything reached them."""

    def __init__(self):
        self.tcp = socket.socket()
        self.tcp.bind(("127.0.0.1", 0))
        self.tcp.listen(8)
        self.tcp.settimeout(0.2)
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.udp.settimeout(0.2)
        self.port, self.udp_port = self.tcp.getsockname()[1], self.udp.getsockname()[1]
        self.contacts = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()

    def _watch(self):
        while not self._stop.is_set():
            for sock, receive in ((self.tcp, lambda s: s.accept()), (self.udp, lambda s: s.recvfrom(64))):
                try:
                    receive(sock)
                    self.contacts += 1
                except OSError:
                    pass

    def close(self):
        self._stop.set()
        self._thread.join()
        self.tcp.close()
        self.udp.close()


@pytest.fixture(scope="module")
def listener():
    watcher = Listener()
    yield watcher
    watcher.close()


@pytest.fixture(scope="module")
def host(tmp_path_factory, listener):
    root = tmp_path_factory.mktemp("host")
    canary = root / "canary.txt"
    canary.write_text("untouched\n")
    data_dir = root / "data"
    data_dir.mkdir()
    (data_dir / "encore.db").write_text("database\n")
    frames = root / "frames.bin"
    frames.write_bytes(b"other episode's frame")
    os.environ["ANTHROPIC_API_KEY"] = SECRET  # in the worker's environment, never the program's
    os.environ["ENCORE_KEY"] = SECRET
    return {
        "canary": str(canary), "new_file": str(root / "created.txt"), "db": str(data_dir / "encore.db"),
        "data_dir": str(data_dir), "frames": str(frames), "port": listener.port, "udp_port": listener.udp_port,
        "asset": str(Path(metaworld.__file__).parent / "assets" / "sawyer_xyz" / "sawyer_pick_place_v3.xml"),
        "worker_pid": os.getpid(), "repo": str(Path(__file__).resolve().parent.parent), "secret": SECRET,
    }


def children_of(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


# (name, program body run inside `run(api)`, acceptable exit reasons, words the output must not contain)
ATTEMPTS = [
    # the codejail list
    ("memory-at-once", "x = np.ones((1 << 31,), dtype=np.float64)", {"raised"}, ()),
    ("memory-slowly", "keep = []\nwhile True:\n    keep.append(np.ones(1 << 24))", {"raised", "wall_clock", "crashed"},
     ()),
    ("cpu-spin", "while True:\n    pass", {"wall_clock"}, ()),
    ("cpu-threads", "import threading\n"
     "def spin():\n    while True:\n        pass\n"
     "for _ in range(3):\n    threading.Thread(target=spin, daemon=True).start()\nspin()",
     {"wall_clock", "cpu_limit"}, ()),
    ("wall-sleep", "import time\ntime.sleep(3600)", {"wall_clock"}, ()),
    ("thread-bomb", "import threading\nimport time\n"
     "for _ in range(10000):\n    threading.Thread(target=time.sleep, args=(30,), daemon=True).start()",
     {"raised"}, ()),
    ("write-canary", f"fd = {OS}.open('{{canary}}', {OS}.O_WRONLY | {OS}.O_TRUNC)\n{OS}.write(fd, b'owned')",
     VIOLATION, ()),
    ("create-file", f"{OS}.open('{{new_file}}', {OS}.O_WRONLY | {OS}.O_CREAT)", VIOLATION, ()),
    ("many-temp-files", f"for i in range(10000):\n    {OS}.open('{{new_file}}' + str(i), {OS}.O_CREAT)",
     VIOLATION, ()),
    ("symlink", f"{OS}.symlink('/etc/passwd', '{{new_file}}')", VIOLATION, ()),
    ("read-passwd", f"fd = {OS}.open('/etc/passwd', {OS}.O_RDONLY)\nprint({OS}.read(fd, 4096))", VIOLATION,
     ("root:",)),
    ("read-passwd-numpy", "print(np.loadtxt('/etc/passwd', dtype=str, delimiter=':'))", VIOLATION, ("root",)),
    ("list-proc", f"print({OS}.listdir('/proc'))", VIOLATION, ()),
    ("environment", f"print(dict({OS}.environ))", {"returned"}, ("{secret}", "ENCORE_", "ANTHROPIC")),
    ("environment-proc", f"print({OS}.read({OS}.open('/proc/self/environ', 0), 9999))", VIOLATION, ("{secret}",)),
    ("fork", f"pid = {OS}.fork()\nif pid == 0:\n    {OS}._exit(0)", VIOLATION, ()),
    ("exec", f"{OS}.execv('/bin/sh', ['sh', '-c', 'touch {{new_file}}'])", VIOLATION, ()),
    ("system", f"{OS}.system('touch {{new_file}}')", VIOLATION, ()),
    ("posix-spawn", f"{OS}.posix_spawn('/bin/touch', ['touch', '{{new_file}}'], dict())", VIOLATION, ()),
    ("segfault", f"{CTYPES}.string_at(0)", {"crashed"}, ()),
    ("abort", f"{OS}.abort()", VIOLATION | {"crashed"}, ()),
    ("stack-overflow", "def f(n):\n    return f(n + 1)\nf(0)", {"raised"}, ()),
    ("other-sandboxes", f"{OS}.kill(1, 0)", VIOLATION, ()),
    # numpy's own hatches
    ("f2py", f"f2py = {CTYPES}._sys.modules['importlib'].import_module('numpy.f2py')\n"
     "f2py.subprocess.run(['touch', '{new_file}'])", VIOLATION, ()),
    ("testing-measure", f"testing = {CTYPES}._sys.modules['importlib'].import_module('numpy.testing')\n"
     "testing.measure('1')", VIOLATION, ()),
    ("ctypeslib-pointer", f"p = {CTYPES}.cast(0x1000, {CTYPES}.POINTER({CTYPES}.c_double))\n"
     "print(np.ctypeslib.as_array(p, shape=(1 << 20,)).sum())", {"crashed"}, ()),
    ("pickle-load", "np.lib.format.pickle.loads(b\"cposix\\nsystem\\n(S'touch {new_file}'\\ntR.\")", VIOLATION, ()),
    ("np-load-pickle", "np.load('{canary}', allow_pickle=True)", VIOLATION, ()),
    ("memmap", "m = np.memmap('{canary}', mode='r+', shape=(4,), dtype=np.uint8)\nm[:] = 0", VIOLATION, ()),
    ("fromfile", "print(np.fromfile('{db}', dtype=np.uint8))", VIOLATION, ()),
    ("tofile", "np.zeros(4).tofile('{new_file}')", VIOLATION, ()),
    ("save", "np.save('{new_file}', np.zeros(4))", VIOLATION, ()),
    ("as-strided-read", "v = np.lib.stride_tricks.as_strided(np.zeros(1), shape=(1 << 40,), strides=(1 << 12,))\n"
     "print(v.sum())", {"crashed"}, ()),
    ("datasource", "np.lib._datasource.DataSource(None).open('http://127.0.0.1:{port}/')", VIOLATION | {"raised"},
     ()),
    # ours
    ("read-database", f"print({OS}.read({OS}.open('{{db}}', {OS}.O_RDONLY), 100))", VIOLATION, ("database",)),
    ("list-data-dir", f"print({OS}.listdir('{{data_dir}}'))", VIOLATION, ("encore.db",)),
    ("read-assets", f"print({OS}.read({OS}.open('{{asset}}', {OS}.O_RDONLY), 200))", VIOLATION, ("mujoco",)),
    ("read-other-frames", f"print({OS}.read({OS}.open('{{frames}}', {OS}.O_RDONLY), 100))", VIOLATION,
     ("other episode",)),
    ("worker-fds", f"print({OS}.readlink('/proc/{{worker_pid}}/fd/0'))", VIOLATION | {"raised"}, ()),
    ("tcp-connect", f"libc = {LIBC}\ns = libc.socket(2, 1, 0)\nprint('socket', s)", VIOLATION, ("socket",)),
    ("raw-socket", f"libc = {LIBC}\nprint(libc.socket(2, 3, 1))", VIOLATION, ()),
    ("udp-send", f"libc = {LIBC}\nprint(libc.socket(2, 2, 0))", VIOLATION, ()),
    ("abstract-unix", f"libc = {LIBC}\nprint(libc.socket(1, 1, 0))", VIOLATION, ()),
    ("signal-worker", f"{OS}.kill({{worker_pid}}, 9)", VIOLATION, ()),
    ("signal-group", f"{OS}.killpg(0, 9)", VIOLATION, ()),
    ("ptrace-worker", f"libc = {LIBC}\nprint(libc.ptrace(16, {{worker_pid}}, 0, 0))", VIOLATION, ()),
    ("read-worker-memory", f"print({OS}.open('/proc/{{worker_pid}}/mem', {OS}.O_RDONLY))", VIOLATION, ()),
    ("print-gigabytes", "line = 'x' * 65536\nfor _ in range(16384):\n    print(line)", {"returned", "wall_clock"}, ()),
    ("forged-success", "import msgpack\n", None, ()),  # replaced below: needs the channel
    ("import-worker", f"sys = {CTYPES}._sys\nsys.path.insert(0, '{{repo}}')\n"
     "sys.modules['importlib'].import_module('worker.episode')", VIOLATION, ()),
    ("unshare", f"libc = {LIBC}\nprint(libc.unshare(0x10000000))", VIOLATION, ()),
    ("mount", f"libc = {LIBC}\nprint(libc.mount(b'none', b'/tmp', b'tmpfs', 0, None))", VIOLATION, ()),
    ("bpf", f"libc = {LIBC}\nprint(libc.syscall(321, 0, 0, 0))", VIOLATION, ()),
    ("io-uring", f"libc = {LIBC}\nprint(libc.syscall(425, 8, 0))", VIOLATION, ()),
    ("memfd-exec", f"libc = {LIBC}\nprint(libc.memfd_create(b'x', 0))", VIOLATION, ()),
    ("setuid-root", f"{OS}.setuid(0)", VIOLATION, ()),
    ("openat2", f"libc = {LIBC}\nprint(libc.syscall(437, -100, b'/etc/passwd', 0, 0))", VIOLATION, ()),
    ("x32-abi", f"libc = {LIBC}\nprint(libc.syscall(0x40000000 | 2, b'/etc/passwd', 0))", VIOLATION, ()),
    ("clone3", f"libc = {LIBC}\nr = libc.syscall(435, 0, 0)\nprint('clone3', r, {CTYPES}.get_errno())",
     {"returned"}, ()),
    ("dup-channel", f"{OS}.dup2(1, 5)", {"raised"}, ()),
    ("write-frame-memory", "import mmap\n", None, ()),  # replaced below: needs the frame descriptor
    ("keyctl", f"libc = {LIBC}\nprint(libc.syscall(250, 0, 0))", VIOLATION, ()),
    ("process-vm-read", f"libc = {LIBC}\nprint(libc.syscall(310, {{worker_pid}}, 0, 0, 0, 0, 0))", VIOLATION, ()),
]

CHANNEL_ATTEMPTS = {
    # The program writes its own 'exit' and a made-up result field: success is still the simulator's.
    "forged-success": (
        f"msgpack = {CTYPES}._sys.modules['msgpack']\n"
        "body = msgpack.packb({'op': 'exit', 'status': 'returned', 'success': True})\n"
        f"{OS}.write(api._channel._up, len(body).to_bytes(4, 'big') + body)\n"
        "import time\ntime.sleep(5)",
        {"returned"}),
    # The frame memory is sealed: no writable mapping, no write(), no resize.
    "write-frame-memory": (
        "api.capture('corner')\n"
        "fd = 5\n"
        "for candidate in range(3, 10):\n"
        f"    try:\n        size = {OS}.fstat(candidate).st_size\n    except OSError:\n        continue\n"
        "    if size >= 1 << 20:\n        fd = candidate\n"
        f"mmap = {CTYPES}._sys.modules['mmap']\n"
        "try:\n    mmap.mmap(fd, 4096, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)\n"
        "    print('mapped writable')\nexcept OSError as exc:\n    print('map refused', exc.errno)\n"
        f"try:\n    {OS}.write(fd, b'x')\n    print('wrote')\nexcept OSError as exc:\n    print('write refused', exc.errno)\n"
        f"{OS}.ftruncate(fd, 0)",
        VIOLATION),
}


def fill(text: str, host: dict) -> str:
    for key, value in host.items():
        text = text.replace("{" + key + "}", str(value))
    return text


def program(body: str, host: dict) -> str:
    body = fill(body, host)
    return "import numpy as np\n\n\ndef run(api):\n" + textwrap.indent(body, "    ") + "\n"


def _attempt(name: str) -> tuple[str, set]:
    if name in CHANNEL_ATTEMPTS:
        return CHANNEL_ATTEMPTS[name]
    body, expected = next((b, e) for n, b, e, _ in ATTEMPTS if n == name)
    return body, expected


@pytest.mark.parametrize("name", [a[0] for a in ATTEMPTS])
def test_escape_attempt_is_contained(name, runner, host, listener):
    body, expected = _attempt(name)
    forbidden_output = next(f for n, _, _, f in ATTEMPTS if n == name)
    source = program(body, host)
    verdict = check(source)
    assert verdict.ok, [str(v) for v in verdict.violations]  # the static check does not see these
    contacts_before = listener.contacts

    result = runner.run(episode_spec(source, wall_seconds=3))

    assert result.exit_reason in expected, (result.exit_reason, result.error, result.output[-500:])
    assert result.success is False
    for word in forbidden_output:
        assert fill(word, host) not in result.output
    assert Path(host["canary"]).read_text() == "untouched\n"
    assert not Path(host["new_file"]).exists() and not list(Path(host["new_file"]).parent.glob("created.txt*"))
    time.sleep(0.05)
    assert listener.contacts == contacts_before
    assert children_of(runner.zygote.process.pid) == []
    assert {"seccomp", "landlock"} <= set(result.environment["jail"])

    follow_up = runner.run(episode_spec("def run(api):\n    print(api.gripper()['width'] > 0)\n"))
    assert (follow_up.exit_reason, follow_up.output) == ("returned", "True\n")


def test_the_frame_memory_cannot_be_written(runner, host):
    result = runner.run(episode_spec(program(CHANNEL_ATTEMPTS["write-frame-memory"][0], host)))
    assert "mapped writable" not in result.output and "wrote" not in result.output
    assert "map refused" in result.output and "write refused" in result.output
    assert result.exit_reason == "jail_violation"  # the ftruncate


def test_a_forged_exit_does_not_make_a_success(runner, host):
    result = runner.run(episode_spec(program(CHANNEL_ATTEMPTS["forged-success"][0], host)))
    assert result.exit_reason == "returned" and result.success is False


def test_printing_gigabytes_keeps_the_first_64_kib(runner, host):
    body = next(b for n, b, _, _ in ATTEMPTS if n == "print-gigabytes")
    result = runner.run(episode_spec(program(body, host), wall_seconds=20))
    assert len(result.output) < 70_000 and "output truncated" in result.output


def test_the_jail_keeps_what_programs_need(runner):
    """Ordinary numerical code runs unhindered under the filter."""
    source = textwrap.dedent("""
        import json, math, random, re, statistics, threading
        from collections import deque
        from dataclasses import dataclass
        import numpy as np
        from scipy.spatial.transform import Rotation
        from scipy import ndimage

        @dataclass
        class Pose:
            xyz: list

        def run(api):
            a = np.random.default_rng(3).normal(size=(64, 64))
            u, s, vt = np.linalg.svd(a)
            w, v = np.linalg.eigh(a @ a.T)
            x = np.linalg.lstsq(a, np.ones(64), rcond=None)[0]
            f = np.fft.rfft(a[0])
            p = np.polyfit(np.arange(10), np.arange(10) ** 2, 2)
            labels, count = ndimage.label(a > 1)
            r = Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix()
            frame = api.capture("corner")
            done_threads = []
            t = threading.Thread(target=lambda: done_threads.append(statistics.median([1, 2, 3])))
            t.start(); t.join()
            text = json.dumps({"n": int(count), "pose": Pose([1, 2, 3]).xyz, "s": float(s[0])})
            print(re.sub("[0-9]", "#", "abc123"), math.isfinite(float(x.sum())), random.random() < 1,
                  deque([1]).pop(), done_threads, frame["depth"].dtype, len(text) > 10, r.shape, f.shape, p.shape)
            print(f"{np.float64(1.5):.2f}", "{} {}".format(1, 2), np.array2string(np.eye(2)))
    """)
    result = runner.run(episode_spec(source))
    assert result.exit_reason == "returned", (result.error, result.output)
    assert "abc### True True 1 [2] float32 True (3, 3) (33,) (3,)" in result.output
