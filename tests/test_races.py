"""Freeze and seal under concurrent requests, on SQLite and PostgreSQL: a real HTTP server in a thread,
requests released together by a barrier. Exactly one seal and one freeze win; the losers get 409; and
a 2xx is only ever sent after its commit (each client reads the database the moment its answer comes)."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
import uvicorn
from sqlalchemy import func, select

from server.app import create_app
from core.models.catalog import Cell
from core.models.runs import Run
from tests.conftest import PICK_PLACE_CELL, auth
from tests.live import free_port

API = "/api/v1"
CELLS = [PICK_PLACE_CELL, "mw.drawer-open.stock.k0", "mw.pick-place.stock.k1"]


@pytest.fixture
def live_url(settings, sessions):
    server = uvicorn.Server(uvicorn.Config(create_app(settings, sessions), host="127.0.0.1", port=free_port(),
                                           log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "the test server did not start"
        time.sleep(0.05)
    yield f"http://127.0.0.1:{server.config.port}"
    server.should_exit = True
    thread.join(10)


def together(calls: list) -> list:
    """Run the calls at once (each in its own thread, released by one barrier); their results in order."""
    barrier = threading.Barrier(len(calls))

    def go(call):
        barrier.wait()
        return call()

    with ThreadPoolExecutor(len(calls)) as pool:
        return list(pool.map(go, calls))


def submit(url: str, key: str, cell: str, source: str) -> int:
    response = httpx.post(f"{url}{API}/cells/{cell}/versions", json={"source": source}, headers=auth(key))
    assert response.status_code == 201, response.text
    return response.json()["id"]


def frozen_version(sessions, cell: str) -> int | None:
    with sessions() as session:
        return session.scalar(select(Cell.frozen_version_id).where(Cell.id == cell))


def sealed_runs(sessions, cell: str) -> list[int]:
    with sessions() as session:
        return list(session.scalars(select(Run.id).where(Run.cell_id == cell, Run.kind == "sealed")))


def test_two_concurrent_freezes_one_wins_and_the_cell_is_frozen_at_the_winner(live_url, keys, sessions):
    admin = keys["admin"]
    for cell in CELLS:
        versions = [submit(live_url, admin, cell, f"def run(api):\n    api.eef()  # {n}\n") for n in range(2)]

        def freeze(version: int):
            response = httpx.post(f"{live_url}{API}/versions/{version}/freeze", headers=auth(admin), timeout=60)
            return version, response, frozen_version(sessions, cell)  # read at once: was it committed?

        outcomes = together([lambda v=v: freeze(v) for v in versions])
        statuses = sorted(response.status_code for _, response, _ in outcomes)
        assert statuses == [200, 409], [(r.status_code, r.text) for _, r, _ in outcomes]
        (winner, _, seen), = [(v, r, seen) for v, r, seen in outcomes if r.status_code == 200]
        (loser,) = [r for _, r, _ in outcomes if r.status_code == 409]
        assert seen == winner  # the 200 came after the commit
        assert f"already frozen at version {winner}" in loser.json()["detail"]
        assert frozen_version(sessions, cell) == winner


def test_eight_concurrent_seals_make_one_sealed_run(live_url, keys, sessions):
    admin = keys["admin"]
    version = submit(live_url, admin, PICK_PLACE_CELL, "def run(api):\n    api.eef()\n")
    assert httpx.post(f"{live_url}{API}/versions/{version}/freeze", headers=auth(admin)).status_code == 200

    def seal():
        response = httpx.post(f"{live_url}{API}/cells/{PICK_PLACE_CELL}/seal", headers=auth(admin), timeout=60)
        return response, sealed_runs(sessions, PICK_PLACE_CELL)

    outcomes = together([seal] * 8)
    statuses = sorted(response.status_code for response, _ in outcomes)
    assert statuses == [202] + [409] * 7, [(r.status_code, r.text) for r, _ in outcomes]
    (accepted, seen), = [(r, seen) for r, seen in outcomes if r.status_code == 202]
    assert seen == [accepted.json()["id"]]  # committed before the 202 was sent
    assert all("evaluated once" in r.json()["detail"] for r, _ in outcomes if r.status_code == 409)
    assert sealed_runs(sessions, PICK_PLACE_CELL) == [accepted.json()["id"]]
    with sessions() as session:
        episodes = session.scalar(select(func.count()).select_from(Run).join(Run.episodes)
                                  .where(Run.id == accepted.json()["id"]))
    assert episodes == 50


def test_the_database_itself_refuses_a_second_sealed_run(sessions, keys):
    """Not a check-then-insert: even a writer that skips the service's check cannot add one."""
    from sqlalchemy.exc import IntegrityError

    from core.database import transaction
    from core.models.programs import ProgramVersion

    with transaction(sessions) as session:
        version = ProgramVersion(cell_id=PICK_PLACE_CELL, number=1, sha256="0" * 64, source="", size=0, check={})
        session.add(version)
        session.flush()
        session.add(Run(cell_id=PICK_PLACE_CELL, version_id=version.id, kind="sealed", seeds=[1]))
        session.add(Run(cell_id=PICK_PLACE_CELL, version_id=version.id, kind="dev", seeds=[51]))
        session.add(Run(cell_id=PICK_PLACE_CELL, version_id=version.id, kind="dev", seeds=[52]))
    with pytest.raises(IntegrityError), transaction(sessions) as session:
        session.add(Run(cell_id=PICK_PLACE_CELL, version_id=version.id, kind="sealed", seeds=[2]))
