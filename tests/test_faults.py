"""Exactly one result per seed, whatever happens: workers killed with SIGKILL mid-band, the server
restarted mid-band, the zygote killed mid-episode. On SQLite, and on PostgreSQL where it runs."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
from sqlalchemy import select

from core.database import make_engine, make_sessionmaker
from core.models.runs import Episode, Run, Worker
from tests.conftest import PICK_PLACE_CELL
from tests.live import LiveServer, encore, worker_processes
from tests.test_escapes import children_of

pytestmark = pytest.mark.e2e
SLOW = "import time\n\ndef run(api):\n    time.sleep(0.4)\n    api.eef()\n"


class Deployment(LiveServer):
    """A restartable `encore serve`, with short leases so that losses show quickly."""

    def __init__(self, tmp_path: Path, database_url: str | None):
        super().__init__(tmp_path, database_url, ENCORE_LEASE_SECONDS="2", ENCORE_POLL_SECONDS="0.05")

    def workers(self) -> list[int]:
        return worker_processes(self.process.pid)

    def zygotes(self) -> list[int]:
        return [z for w in self.workers() for z in children_of(w)]

    def sealed_band(self) -> int:
        program = self.directory / "slow.py"
        program.write_text(SLOW)
        version = json.loads(encore("submit", str(program), "--cell", PICK_PLACE_CELL, "--json", env=self.env).stdout)
        encore("freeze", str(version["id"]), env=self.env)
        return json.loads(encore("seal", PICK_PLACE_CELL, "--json", env=self.env).stdout)["id"]

    def episodes(self, run_id: int) -> tuple[list[Episode], object]:
        """The run's end (read first: the episodes read after it are at least as new) and its episodes."""
        engine = make_engine(self.database_url)
        with make_sessionmaker(engine)() as session:
            finished = session.get(Run, run_id).finished_at
            rows = list(session.scalars(select(Episode).where(Episode.run_id == run_id).order_by(Episode.seed)))
        engine.dispose()
        return rows, finished

    def wait_for_band(self, run_id: int, timeout: float = 240) -> list[Episode]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rows, finished = self.episodes(run_id)
            if finished:
                return rows
            time.sleep(0.5)
        raise AssertionError(f"band not complete: {[e.state for e in self.episodes(run_id)[0]]}")

    def progress(self, run_id: int) -> int:
        return sum(e.state in ("done", "failed") for e in self.episodes(run_id)[0])

    def kill_a_worker_mid_episode(self, spare: list[int] = (), timeout: float = 60) -> tuple[int, int]:
        """SIGKILL a worker while it holds an episode's lease, not one of the `spare` episodes; returns the
        (episode, attempt) it lost. A kill that lands after the worker recorded its result (it raced the
        kill) does not count: another is tried."""
        engine, deadline = make_engine(self.database_url), time.monotonic() + timeout
        try:
            while time.monotonic() < deadline:
                with make_sessionmaker(engine)() as session:
                    held = session.execute(
                        select(Worker.pid, Episode.id, Episode.attempt)
                        .join(Episode, (Episode.id == Worker.episode_id) & (Episode.lease_owner == Worker.id))
                        .where(Episode.state == "leased", Worker.pid.in_(self.workers()), Episode.id.notin_(spare))
                    ).first()
                if held is None:
                    time.sleep(0.05)
                    continue
                os.kill(held.pid, signal.SIGKILL)
                wait_until(lambda: not alive(held.pid), timeout=10)
                with make_sessionmaker(engine)() as session:
                    episode = session.get(Episode, held.id)
                    if episode.state == "leased" and episode.attempt == held.attempt:
                        return held.id, held.attempt
            raise AssertionError("no worker held a lease to lose")
        finally:
            engine.dispose()


@pytest.fixture(params=["sqlite", "postgresql"])
def deployment(request, tmp_path):
    from tests.conftest import PG_SKIP, create_postgres_schema, drop_postgres_schema
    import uuid

    schema = None
    if request.param == "postgresql":
        if PG_SKIP:
            pytest.skip(PG_SKIP)
        schema = f"encore_faults_{uuid.uuid4().hex[:8]}"
    service = Deployment(tmp_path, create_postgres_schema(schema) if schema else None)
    service.start()
    yield service
    if service.process.poll() is None:
        service.stop()
    if schema:
        drop_postgres_schema(schema)


def assert_exactly_one_result_per_seed(rows: list[Episode]) -> None:
    assert [e.seed for e in rows] == list(range(1, 51))
    assert all(e.state == "done" and e.exit_reason == "returned" and e.finished_at for e in rows), \
        [(e.seed, e.state, e.exit_reason, e.error) for e in rows if e.state != "done" or e.exit_reason != "returned"]


def wait_until(predicate, timeout=60):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.1)


def alive(pid: int) -> bool:
    """Whether process `pid` still runs (a zombie, killed and not yet reaped by its parent, does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_workers_killed_mid_band(deployment):
    run_id = deployment.sealed_band()
    lost = []
    for kill in range(3):
        wait_until(lambda: deployment.progress(run_id) >= 6 * (kill + 1))
        # Each time another episode: one that lost max_attempts (3) workers is failed, as it should be.
        lost.append(deployment.kill_a_worker_mid_episode(spare=[episode for episode, _ in lost]))
    rows = deployment.wait_for_band(run_id)
    assert_exactly_one_result_per_seed(rows)
    by_id = {e.id: e for e in rows}
    for episode_id, attempt in lost:  # each lost lease was noticed, recorded as the infrastructure's, and retried
        episode = by_id[episode_id]
        assert attempt in [error["attempt"] for error in episode.infra_errors], episode.infra_errors
        assert episode.attempt > attempt
    assert all(len(e.infra_errors) <= e.attempt - 1 for e in rows)


def test_the_server_restarted_mid_band(deployment):
    run_id = deployment.sealed_band()
    wait_until(lambda: deployment.progress(run_id) >= 10)
    deployment.stop()  # workers hand their episodes back
    assert 10 <= deployment.progress(run_id) < 50
    deployment.start()
    assert_exactly_one_result_per_seed(deployment.wait_for_band(run_id))


def test_the_zygote_killed_mid_episode(deployment):
    run_id = deployment.sealed_band()
    killed = 0
    for _ in range(3):
        wait_until(lambda: deployment.progress(run_id) >= 5 * (killed + 1) and deployment.zygotes())
        zygotes = deployment.zygotes()
        if zygotes:
            os.kill(zygotes[0], signal.SIGKILL)
            killed += 1
    rows = deployment.wait_for_band(run_id)
    assert killed >= 2
    assert_exactly_one_result_per_seed(rows)  # none recorded as the program's crash
