"""Where worker loops run. The database is the system of record either way: an executor only runs
`WorkerLoop`s, which claim episodes with leases and write results fenced by their attempt number.

- LocalExecutor: N `encore worker` processes on this machine, restarted if one dies (the default).
- RayExecutor: N Ray actors, each running a WorkerLoop, on a Ray cluster (or a local Ray instance).
  Ray's own retries and lineage re-execution are harmless here: a repeated or stale attempt cannot
  write a result, because only the lease holder's attempt can.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from core.config import Settings
from sandbox import policy

log = logging.getLogger("encore.executor")
RESTART_BACKOFF_SECONDS = 2.0
STOP_GRACE_SECONDS = 6.0  # then SIGKILL: `encore serve` must be gone, workers and zygotes too, within 10 s


def worker_environment(settings: Settings) -> dict:
    return {
        **policy.ONE_THREAD,  # unless set otherwise: a worker owns one CPU
        **os.environ,
        "ENCORE_DATA_DIR": str(Path(settings.data_dir).resolve()),
        "ENCORE_DATABASE_URL": settings.resolved_database_url(),
    }


class LocalExecutor:
    """`encore worker` processes, each pinned to a CPU, restarted if one dies, and gone when this process is
    (each watches for its supervisor's death: see WorkerLoop.watch_supervisor in worker/main.py)."""

    def __init__(self, settings: Settings, count: int):
        self.settings, self.count = settings, count
        self.processes: list[subprocess.Popen] = []
        self._stopping = threading.Event()
        self._monitor = threading.Thread(target=self._watch, daemon=True)

    def _spawn(self, index: int) -> subprocess.Popen:
        command = [sys.executable, "-m", "server.cli.main", "worker", "--name", f"local-{index}-{os.getpid()}",
                   "--cpu", str(index % (os.cpu_count() or 1)), "--supervisor", str(os.getpid())]
        return subprocess.Popen(command, env=worker_environment(self.settings))

    def start(self) -> "LocalExecutor":
        self.processes = [self._spawn(i) for i in range(self.count)]
        self._monitor.start()
        return self

    def _watch(self) -> None:
        while not self._stopping.wait(RESTART_BACKOFF_SECONDS):
            for index, process in enumerate(self.processes):
                if process.poll() is not None and not self._stopping.is_set():
                    log.warning("worker %d exited with %s; restarting", index, process.returncode)
                    self.processes[index] = self._spawn(index)

    def stop(self) -> None:
        self._stopping.set()
        if self._monitor.is_alive():
            self._monitor.join()  # so that no restart slips in after the workers were told to stop
        for process in self.processes:
            if process.poll() is None:
                process.terminate()
        deadline = time.monotonic() + STOP_GRACE_SECONDS
        for process in self.processes:
            try:
                process.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


class RayExecutor:
    """WorkerLoops as Ray actors. `address` is a Ray cluster ("auto", "ray://..."), or None for a local one."""

    def __init__(self, settings: Settings, count: int, address: str | None = None):
        self.settings, self.count, self.address = settings, count, address
        self.actors: list = []
        self.runs: list = []

    def start(self) -> "RayExecutor":
        import ray

        if not ray.is_initialized():
            options = {"address": self.address} if self.address else {"num_cpus": max(self.count, 1),
                                                                       "include_dashboard": False}
            ray.init(log_to_driver=False, runtime_env={"env_vars": _ray_env(self.settings)}, **options)
        actor = ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=-1)(RayWorker)
        settings = self.settings.model_dump(mode="json")
        self.actors = [actor.remote(settings, f"ray-{i}-{os.getpid()}") for i in range(self.count)]
        self.runs = [a.run.remote() for a in self.actors]
        return self

    def stop(self) -> None:
        import ray

        for actor in self.actors:
            ray.kill(actor, no_restart=True)
        self.actors, self.runs = [], []

    def shutdown(self) -> None:
        import ray

        self.stop()
        if ray.is_initialized():
            ray.shutdown()


def _ray_env(settings: Settings) -> dict:
    keep = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "ANTHROPIC_API_KEY", "ENCORE_PERCEPTION_URL")
    return {k: v for k, v in worker_environment(settings).items() if k.startswith("ENCORE_") or k in keep}


class RayWorker:
    """A Ray actor that runs one WorkerLoop until it is killed."""

    def __init__(self, settings: dict, name: str):
        from worker.main import WorkerLoop

        self.loop = WorkerLoop(Settings(**settings), name)

    def run(self) -> None:
        self.loop.run()


def make_executor(settings: Settings):
    if settings.executor == "ray":
        return RayExecutor(settings, settings.workers, settings.ray_address)
    if settings.executor == "local":  # and the workers of LIBERO's environment, where it is installed
        from worker.environments import WithOtherEnvironments

        return WithOtherEnvironments(LocalExecutor(settings, settings.workers), settings)
    raise ValueError(f"unknown executor {settings.executor!r}: local or ray")
