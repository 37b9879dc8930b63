"""A sealed band tells nobody, admins included, which seed is where or when it finished: every route and
page is polled mid-band (leases held, episodes finished, an attempt failed for the worker's sake) and no
individual seed, lease time, finish time or duration of the band shows; and its seeds are claimed in a
random order, not in seed order."""

from __future__ import annotations

from datetime import datetime, timezone

from sqlalchemy import update

from core.models.catalog import Cell
from core.database import transaction
from core import queue
from core.models.runs import Episode
from tests.conftest import PICK_PLACE_CELL, auth
from tests.test_sealing import fill, get_routes

API = "/api/v1"
LO, HI = 700001, 700050  # a band of seeds no page would print by chance
LEASE_UNTIL = datetime(2099, 3, 4, 5, 6, 7, tzinfo=timezone.utc)
FINISHED_AT = datetime(2098, 1, 2, 3, 4, 5, tzinfo=timezone.utc)
WALL = 4321.5
FAILURE = "sealed-infrastructure-failure-marker"
LEAKS = ("2099", "2098", "4321", FAILURE, "so far", "years")


def sealed_band(client, keys, sessions) -> int:
    with transaction(sessions) as session:
        session.execute(update(Cell).where(Cell.id == PICK_PLACE_CELL).values(sealed_seed_lo=LO, sealed_seed_hi=HI))
    agent = auth(keys["agent"])
    version = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", json={"source": "def run(api):\n    api.eef()\n"},
                          headers=agent).json()
    assert client.post(f"{API}/versions/{version['id']}/freeze", headers=agent).status_code == 200
    response = client.post(f"{API}/cells/{PICK_PLACE_CELL}/seal", headers=auth(keys["admin"]))
    assert response.status_code == 202
    return response.json()["id"]


def result(seed: int) -> dict:
    return {"success": seed % 2 == 0, "exit_reason": "returned", "steps": 10, "sim_time": 0.1, "wall_time": WALL,
            "calls": {}, "error": None, "output": "", "trace": [], "environment": {}, "timing": {"program": WALL}}


def test_claims_of_a_sealed_band_are_not_in_seed_order(client, keys, sessions):
    sealed_band(client, keys, sessions)
    claimed = []
    while (job := queue.claim(sessions, "w", 30)) is not None:
        claimed.append(job.seed)
    assert sorted(claimed) == list(range(LO, HI + 1))
    assert claimed != sorted(claimed) and claimed != sorted(claimed, reverse=True)


def test_no_route_or_page_tells_where_a_sealed_band_is_or_when_its_seeds_finished(client, keys, sessions):
    run_id = sealed_band(client, keys, sessions)
    for n in range(3):
        queue.register_worker(sessions, f"w{n}", 4000 + n, {"jail": ["session"]})
    done = []
    for _ in range(10):
        job = queue.claim(sessions, "w0", 30)
        assert queue.record_result(sessions, job, result(job.seed))
        done.append(job.episode_id)
    failed = queue.claim(sessions, "w0", 30)
    assert queue.record_infra_failure(sessions, failed, FAILURE, 3)  # requeued for another attempt
    held = [queue.claim(sessions, f"w{n}", 30) for n in (1, 2)]  # two workers inside the band now
    with transaction(sessions) as session:
        session.execute(update(Episode).where(Episode.id.in_(done)).values(finished_at=FINISHED_AT))
        session.execute(update(Episode).where(Episode.id.in_([j.episode_id for j in held]))
                        .values(lease_expires_at=LEASE_UNTIL))

    client.app.state.events_poll_seconds, client.app.state.events_max_seconds = 0.05, 0.3
    ids = {"cell_id": PICK_PLACE_CELL, "run_id": run_id, "seed": LO, "version": 1, "version_id": 1,
           "task_id": "mw.pick-place", "axis": "stock", "sha256": "0" * 64, "path": "pack.json",
           "name": "x.jpg", "session_id": 1}
    inner_seeds = [str(s) for s in range(LO + 1, HI)]  # the band's ends are in its description
    probed = set()
    for role in ("admin", "agent"):
        for route in get_routes(client.app):
            response = client.get(fill(route, ids), headers=auth(keys[role]), follow_redirects=False)
            body = response.text
            probed.add(route)
            assert not [s for s in inner_seeds if s in without_band(body)], (role, route)
            assert not [leak for leak in LEAKS if leak in body], (role, route)
    assert {"/workers", f"{API}/runs/{{run_id}}", "/runs/{run_id}", "/events/runs/{run_id}", "/"} <= probed

    workers = client.get("/workers", headers=auth(keys["admin"])).text
    assert workers.count("(sealed band)") == 2 and "2 episode(s)" in workers  # busy, and on what run: that is all


def without_band(body: str) -> str:
    """The body less the run's list of seeds (the band itself, the same whatever state each seed is in)."""
    seeds = ",".join(map(str, range(LO, HI + 1)))
    return body.replace(f'"seeds":[{seeds}]', "").replace(f'"seeds": [{", ".join(seeds.split(","))}]', "")
