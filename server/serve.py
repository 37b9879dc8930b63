"""`encore serve`: migrate, load the built-in catalog, start local workers, serve HTTP."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import uvicorn

from server.app import create_app
from server.auth.service import create_key, has_admin
from server.catalog.service import sync_builtin
from server.config import Settings
from server.database import make_engine, make_sessionmaker, transaction, upgrade

log = logging.getLogger("encore.serve")
RESTART_BACKOFF_SECONDS = 2.0
STOP_GRACE_SECONDS = 10.0


def prepare(settings: Settings) -> str | None:
    """Migrate and load the catalog; returns a new admin key if the database had none."""
    settings.ensure_data_dir()
    url = settings.resolved_database_url()
    upgrade(url)
    factory = make_sessionmaker(make_engine(url))
    with transaction(factory) as session:
        sync_builtin(session)
        if has_admin(session):
            return None
        _key, plaintext = create_key(session, "admin", [], name="first admin (created by encore serve)")
    key_file = settings.data_dir / "admin.key"
    key_file.write_text(plaintext + "\n")
    key_file.chmod(0o600)
    return plaintext


class WorkerPool:
    """N `encore worker` processes, restarted if one dies."""

    def __init__(self, settings: Settings, count: int):
        self.settings, self.count = settings, count
        self.processes: list[subprocess.Popen] = []
        self._stopping = threading.Event()
        self._monitor = threading.Thread(target=self._watch, daemon=True)

    def _environment(self) -> dict:
        return {
            **os.environ,
            "ENCORE_DATA_DIR": str(Path(self.settings.data_dir).resolve()),
            "ENCORE_DATABASE_URL": self.settings.resolved_database_url(),
        }

    def _spawn(self, index: int) -> subprocess.Popen:
        command = [sys.executable, "-m", "server.cli.main", "worker", "--name", f"local-{index}-{os.getpid()}",
                   "--cpu", str(index % (os.cpu_count() or 1))]
        return subprocess.Popen(command, env=self._environment())

    def start(self) -> "WorkerPool":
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


def serve(settings: Settings) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    admin_key = prepare(settings)
    base = f"http://{settings.host}:{settings.port}"
    print(f"Encore on {base}", flush=True)
    print(f"  database   {settings.resolved_database_url()}", flush=True)
    print(f"  workers    {settings.workers} local", flush=True)
    print(f"  API docs   {base}/docs", flush=True)
    print(f"  dashboard  {base}/", flush=True)
    if admin_key:
        print(f"  admin key  {admin_key}  (also in {settings.data_dir / 'admin.key'})", flush=True)
    pool = WorkerPool(settings, settings.workers).start()
    try:
        uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
    finally:
        pool.stop()
