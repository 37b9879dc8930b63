"""Coordinator benchmarks: a 50-episode sealed band with one and with two local workers (throughput
and their ratio, measured in the same run), and the coordinator's own cost per episode (claim, record,
release) on SQLite and on PostgreSQL.

    .venv/bin/python bench/coordinator.py   (PostgreSQL at ENCORE_TEST_POSTGRES_URL, as the tests use it)
"""

from __future__ import annotations

import statistics
import time
import uuid

from _service import ADMIN, ROOT, deployment, wait_for

from core.database import make_engine, make_sessionmaker, transaction, upgrade
from server.catalog.service import sync_builtin
from server.programs.service import freeze, submit
from core import queue
from server.runs.service import create_dev_run, create_sealed_run

EXAMPLE = ROOT / "examples" / "metaworld_pick_place.py"
CELL = "mw.pick-place.stock.k0"
RESULT = {"success": False, "exit_reason": "returned", "steps": 1, "sim_time": 0.0, "wall_time": 0.0, "calls": {},
          "error": None, "output": "", "trace": [], "environment": {}, "timing": {}}


def band_throughput(workers: int) -> float:
    with deployment(workers=workers) as sessions:
        with transaction(sessions) as session:
            version, _ = submit(session, ADMIN, CELL, EXAMPLE.read_text())
            freeze(session, ADMIN, version.id)
            run_id = create_sealed_run(session, ADMIN, CELL).id
        started = time.monotonic()
        wait_for(sessions, [run_id])
        return 50 / (time.monotonic() - started)


def overhead(url: str, episodes: int = 200) -> dict[str, float]:
    upgrade(url)
    sessions = make_sessionmaker(make_engine(url))
    with transaction(sessions) as session:
        sync_builtin(session)
        version, _ = submit(session, ADMIN, CELL, f"def run(api):\n    pass  # {uuid.uuid4()}\n")
        for start in range(0, episodes, 15):
            create_dev_run(session, ADMIN, version.id, list(range(51, 51 + min(15, episodes - start))))
    timings = {"claim": [], "renew": [], "record": []}
    for _ in range(episodes):
        started = time.perf_counter()
        job = queue.claim(sessions, "bench", 60)
        timings["claim"].append(time.perf_counter() - started)
        started = time.perf_counter()
        queue.renew(sessions, job, 60)
        timings["renew"].append(time.perf_counter() - started)
        started = time.perf_counter()
        queue.record_result(sessions, job, RESULT)
        timings["record"].append(time.perf_counter() - started)
    return {op: statistics.median(values) * 1000 for op, values in timings.items()}


def main() -> None:
    one, two = band_throughput(1), band_throughput(2)
    print("a 50-episode sealed band (pick-place reference program), local workers")
    print(f"  1 worker   {one:.2f} episodes/s")
    print(f"  2 workers  {two:.2f} episodes/s   ratio {two / one:.2f}")

    print("\ncoordinator cost per episode, median ms (claim with a lease, one renewal, record the result)")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        backends = {"SQLite (WAL)": f"sqlite:///{tmp}/bench.db"}
        schema = f"encore_bench_{uuid.uuid4().hex[:8]}"
        try:
            from tests.conftest import create_postgres_schema, drop_postgres_schema, postgres_unavailable

            if postgres_unavailable() is None:
                backends["PostgreSQL"] = create_postgres_schema(schema)
        except ImportError:
            pass
        for name, url in backends.items():
            figures = overhead(url)
            print(f"  {name:<13} claim {figures['claim']:.2f}  renew {figures['renew']:.2f}  "
                  f"record {figures['record']:.2f}  total {sum(figures.values()):.2f}")
        if "PostgreSQL" in backends:
            drop_postgres_schema(schema)


if __name__ == "__main__":
    main()
