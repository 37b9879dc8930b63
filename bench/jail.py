"""Jail benchmarks: child start (zygote fork vs a fresh interpreter), a child's whole life and the CPU
it costs (an empty program and a numpy-heavy one), the round trip of a tiny API call, and the
transfer of a 256x256 RGB-D frame (sealed memfd vs the pipe, measured side by side).

    .venv/bin/python bench/jail.py
"""

from __future__ import annotations

import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._service import cpu_seconds, machine_yardstick_ms  # noqa: E402
from sandbox import jail, protocol  # noqa: E402
from sandbox.frames import FrameReader, FrameWriter  # noqa: E402
from sandbox.launcher import ZygoteClient  # noqa: E402
from worker.episode import EpisodeRunner, EpisodeSpec  # noqa: E402

REPEATS = 40


def ms(seconds: float) -> str:
    return f"{seconds * 1000:.2f} ms"


def child_start() -> None:
    zygote = ZygoteClient().start()
    forked = []
    for _ in range(REPEATS):
        started = time.perf_counter()
        program = zygote.spawn(jail.Limits())
        protocol.recv(program.up_fd, max_bytes=64, arrays=False, deadline=time.monotonic() + 10)  # its hello
        forked.append(time.perf_counter() - started)
        program.kill()
    zygote.close()
    fresh = []
    for _ in range(REPEATS // 4):
        started = time.perf_counter()
        subprocess.run([sys.executable, "-I", "-c", "import numpy"], check=True)
        fresh.append(time.perf_counter() - started)
    print("child start (ready to run a program)")
    print(f"  zygote fork, all layers   median {ms(statistics.median(forked))}   "
          f"p90 {ms(sorted(forked)[int(0.9 * len(forked))])}   (target <= 10 ms)")
    print(f"  fresh interpreter + numpy median {ms(statistics.median(fresh))}   "
          f"ratio {statistics.median(fresh) / statistics.median(forked):.1f}x")


EMPTY_PROGRAM = "def run(api):\n    pass\n"
# Three point clouds from a 256x256 depth image, as a perception program makes them: its arrays are
# memory the child has never touched.
NUMPY_PROGRAM = """
import numpy as np

def run(api):
    depth = np.linspace(0.5, 1.5, 256 * 256, dtype=np.float32).reshape(256, 256)
    for _ in range(3):
        v, u = np.indices(depth.shape)
        cloud = np.stack([(u - 128) / 200 * depth, (v - 128) / 200 * depth, depth, np.ones_like(depth)], axis=-1)
        points = cloud.reshape(-1, 4) @ np.eye(4).T
        np.median(points[(points[:, 0] > 0.1) & (points[:, 2] < 1.2)], axis=0)
"""


def child_life() -> None:
    """Spawn, hello, the program's source, its exit message, killed and reaped, one child after another:
    the wall time of each, and the CPU the zygote and its children spent (the zygote's own, and that of
    the children it reaped)."""
    print("a child's whole life (spawn to reaped), one after another")
    for label, source in (("empty program", EMPTY_PROGRAM), ("numpy program", NUMPY_PROGRAM)):
        zygote = ZygoteClient().start()
        for _ in range(3):
            _live_once(zygote, source)
        walls, cpu = [], cpu_seconds(zygote.process.pid, reaped=True)
        for _ in range(REPEATS):
            started = time.perf_counter()
            _live_once(zygote, source)
            walls.append(time.perf_counter() - started)
        cpu = (cpu_seconds(zygote.process.pid, reaped=True) - cpu) / REPEATS
        zygote.close()
        print(f"  {label:<14} median {ms(statistics.median(walls))}   CPU of the zygote and child {ms(cpu)}")


def _live_once(zygote: ZygoteClient, source: str) -> None:
    program = zygote.spawn(jail.Limits())
    deadline = time.monotonic() + 10
    protocol.recv(program.up_fd, max_bytes=64, arrays=False, deadline=deadline)  # its hello
    protocol.send(program.down_fd, {"op": "start", "source": source}, deadline=deadline)
    message = protocol.recv(program.up_fd, max_bytes=1 << 16, arrays=False, deadline=deadline)
    if message.get("op") != "exit" or message.get("status") != "returned":
        raise RuntimeError(f"the program did not return: {message}")
    program.kill()


ROUND_TRIP_PROGRAM = """
import json
import time

def run(api):
    samples = []
    for _ in range(3000):
        started = time.perf_counter()
        api.eef()
        samples.append(time.perf_counter() - started)
    samples.sort()
    print(json.dumps({"median": samples[len(samples) // 2], "p90": samples[int(len(samples) * 0.9)]}))
"""


def round_trip() -> None:
    runner = EpisodeRunner()
    spec = EpisodeSpec("metaworld", "pick-place-v3", 51, 500, ["corner"], ROUND_TRIP_PROGRAM,
                       hashlib.sha256(ROUND_TRIP_PROGRAM.encode()).hexdigest())
    result = runner.run(spec)
    runner.close()
    figures = json.loads(result.output)
    print("round trip of api.eef() from the jailed program (includes serving it from Meta-World)")
    print(f"  median {figures['median'] * 1e6:.0f} us   p90 {figures['p90'] * 1e6:.0f} us   (target median <= 100 us)")


def frame_transfer() -> None:
    rgb = np.random.default_rng(0).integers(0, 255, (256, 256, 3), dtype=np.uint8)
    depth = np.random.default_rng(1).random((256, 256), dtype=np.float32)
    frame = {"ok": {"rgb": rgb, "depth": depth, "K": np.eye(3), "T_base_cam": np.eye(4)}}
    results = {}
    for label, use_memfd in (("pipe (inline)", False), ("sealed memfd", True)):
        writer = FrameWriter()
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the receiver: decode (copying out of the memory) and acknowledge
            reader = FrameReader(writer.fd)
            for _ in range(REPEATS * 5 + 1):
                protocol.recv(down_r, max_bytes=protocol.MAX_REPLY_BYTES, arrays=True, frames=reader)
                protocol.send(up_w, {"ok": 1})
            os._exit(0)
        samples, tiny = [], []
        for i in range(REPEATS * 5):
            started = time.perf_counter()
            protocol.send(down_w, frame, frames=writer if use_memfd else None)
            protocol.recv(up_r, max_bytes=64, arrays=False)
            samples.append(time.perf_counter() - started)
        started = time.perf_counter()
        protocol.send(down_w, {"ok": 1})
        protocol.recv(up_r, max_bytes=64, arrays=False)
        tiny.append(time.perf_counter() - started)
        os.waitpid(pid, 0)
        for fd in (down_r, down_w, up_r, up_w):
            os.close(fd)
        writer.close()
        results[label] = statistics.median(samples)
    print(f"transfer of a 256x256 RGB-D frame ({rgb.nbytes + depth.nbytes} bytes), round trip with an ack")
    for label, value in results.items():
        print(f"  {label:<15} median {ms(value)}")
    print(f"  memfd / pipe    {results['sealed memfd'] / results['pipe (inline)']:.2f}   (target <= 0.25 ms)")


if __name__ == "__main__":
    os.sched_setaffinity(0, {0})  # as a worker pins itself, its zygote and its programs to one CPU
    print(f"machine yardstick (bench/_service.py): {machine_yardstick_ms()} ms")
    child_start()
    child_life()
    round_trip()
    frame_transfer()
