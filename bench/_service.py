"""A throwaway deployment for benchmarks: a migrated SQLite database with the built-in catalog, and
`encore worker` processes running against it."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from server.auth.service import Principal  # noqa: E402
from server.catalog.service import sync_builtin  # noqa: E402
from core.database import make_engine, make_sessionmaker, transaction, upgrade  # noqa: E402
from core.models.runs import Run  # noqa: E402

ADMIN = Principal(key_id=None, role="admin", cell_ids=frozenset())


def cpu_seconds(pid: int, reaped: bool = False) -> float:
    """User and system CPU time of a process so far; with `reaped`, that of the children it has reaped too."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return sum(int(f) for f in fields[11:(15 if reaped else 13)]) / os.sysconf("SC_CLK_TCK")


def machine_yardstick_ms() -> float:
    """This machine's speed today: the fastest of three runs of a fixed pure-Python loop (a million
    additions), in ms. The VMs here ran the same code up to three times slower from one day to the next,
    so figures from different days compare only beside this."""
    def once() -> float:
        started, total = time.perf_counter(), 0
        for i in range(1_000_000):
            total += i
        return (time.perf_counter() - started) * 1000
    return round(min(once() for _ in range(3)), 1)


@contextmanager
def deployment(workers: int = 1, database_url: str | None = None):
    with tempfile.TemporaryDirectory(prefix="encore-bench-") as data_dir:
        url = database_url or f"sqlite:///{data_dir}/encore.db"
        upgrade(url)
        sessions = make_sessionmaker(make_engine(url))
        with transaction(sessions) as session:
            sync_builtin(session)
        env = {**os.environ, "ENCORE_DATABASE_URL": url, "ENCORE_DATA_DIR": data_dir, "ENCORE_POLL_SECONDS": "0.05"}
        processes = [subprocess.Popen([sys.executable, "-m", "server.cli.main", "worker", "--cpu", str(i)], env=env,
                                      stderr=subprocess.DEVNULL) for i in range(workers)]
        try:
            yield sessions
        finally:
            for process in processes:
                process.terminate()
            for process in processes:
                process.wait(30)


def wait_for(sessions, run_ids: list[int], timeout: float = 1800) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with sessions() as session:
            if all(session.get(Run, run_id).finished_at for run_id in run_ids):
                return
        time.sleep(0.2)
    raise TimeoutError("runs did not finish")
