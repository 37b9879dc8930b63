"""A live `encore serve` for end-to-end tests: started on a free port against a data directory (and
PostgreSQL where asked), driven through the CLI, stopped with the interrupt a user would send."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import threading
from contextlib import contextmanager

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def serve_in_thread(app, timeout: float = 30):
    """A real uvicorn serving the app on a free port, in a thread of this process; yields its URL."""
    import uvicorn

    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=free_port(), log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "the test server did not start"
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{server.config.port}"
    finally:
        server.should_exit = True
        thread.join(10)


def worker_processes(server_pid: int) -> list[int]:
    """The `encore worker` processes an `encore serve` started."""
    return _children_running(server_pid, b"\0worker\0")


def http_processes(server_pid: int) -> list[int]:
    """The HTTP processes an `encore serve` started (ENCORE_HTTP_PROCESSES; multiprocessing's spawned children)."""
    return _children_running(server_pid, b"spawn_main")


def _children_running(pid: int, command_part: bytes) -> list[int]:
    from tests.test_escapes import children_of

    def runs(child: int) -> bool:
        try:
            return command_part in Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            return False

    return [child for child in children_of(pid) if runs(child)]


def encore(*args, env, check=True) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "server.cli.main", *args], env=env, capture_output=True,
                            text=True, timeout=300)
    if check and result.returncode != 0:
        raise AssertionError(f"encore {' '.join(args)} failed ({result.returncode}): {result.stderr}")
    return result


def wait_for_job(url: str, key: str, response: httpx.Response, timeout: float = 180) -> dict:
    """The job a 202 response started (an upload, an analysis run), once the live server's workers finished it."""
    assert response.status_code == 202, response.text
    job, deadline = response.json(), time.monotonic() + timeout
    while job["state"] not in ("done", "failed") and time.monotonic() < deadline:
        time.sleep(0.25)
        job = httpx.get(f"{url}/api/v1/jobs/{job['id']}", headers={"Authorization": f"Bearer {key}"}, timeout=30).json()
    return job


class LiveServer:
    def __init__(self, directory: Path, database_url: str | None = None, workers: int = 2, **environment):
        self.directory = directory
        # The built-in tasks' demonstrations are not recorded unless a test asks (ENCORE_BUILTIN_DEMOS=true).
        self.env = {**os.environ, "ENCORE_DATA_DIR": str(directory / "data"), "ENCORE_BUILTIN_DEMOS": "false",
                    **environment}
        self.env.pop("ENCORE_DATABASE_URL", None)
        if database_url:
            self.env["ENCORE_DATABASE_URL"] = database_url
        self.database_url = database_url or f"sqlite:///{directory / 'data' / 'encore.db'}"
        self.worker_count = workers
        self.process: subprocess.Popen | None = None
        self.log_path = directory / "serve.log"

    def start(self) -> "LiveServer":
        port = free_port()
        self._log = open(self.log_path, "a")
        self.process = subprocess.Popen([sys.executable, "-m", "server.cli.main", "serve", "--port", str(port),
                                         "--workers", str(self.worker_count)], env=self.env, stdout=self._log,
                                        stderr=subprocess.STDOUT)
        self.url = f"http://127.0.0.1:{port}"
        self._wait_until_up()
        self.env["ENCORE_URL"] = self.url
        self.env["ENCORE_KEY"] = (self.directory / "data" / "admin.key").read_text().strip()
        return self

    def _wait_until_up(self, timeout: float = 90) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise AssertionError("encore serve exited:\n" + self.log_path.read_text()[-3000:])
            try:
                if httpx.get(f"{self.url}/api/v1/health", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        raise AssertionError("encore serve did not come up:\n" + self.log_path.read_text()[-3000:])

    def stop(self) -> int:
        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._log.close()
        return self.process.returncode

    def log(self) -> str:
        return self.log_path.read_text()[-3000:]
