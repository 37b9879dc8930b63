"""Freeze and seal: a frozen cell takes nothing new; a sealed band reveals no per-episode outcome
through any route, to either kind of key, until it completes; then all of it is released at once."""

import re

import pytest
from fastapi.routing import APIRoute

from core import queue
from tests.conftest import PICK_PLACE_CELL, auth

API = "/api/v1"
MARKER = "sealed-outcome-marker"
GOOD = "def run(api):\n    api.eef()\n"


@pytest.fixture
def frozen(client, keys):
    version = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", json={"source": GOOD},
                          headers=auth(keys["agent"])).json()
    response = client.post(f"{API}/versions/{version['id']}/freeze", headers=auth(keys["agent"]))
    assert response.status_code == 200
    return version


def test_a_frozen_cell_takes_no_versions_and_no_development_runs(client, keys, frozen):
    agent = auth(keys["agent"])
    assert client.get(f"{API}/cells/{PICK_PLACE_CELL}", headers=agent).json()["frozen_version"] == frozen["id"]
    again = client.post(f"{API}/versions/{frozen['id']}/freeze", headers=agent)
    assert again.status_code == 409 and "already frozen" in again.json()["detail"]
    new = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", json={"source": GOOD + "# v2\n"}, headers=agent)
    assert new.status_code == 409 and "frozen" in new.json()["detail"]
    run = client.post(f"{API}/versions/{frozen['id']}/runs", json={"seeds": [51]}, headers=agent)
    assert run.status_code == 409 and "development runs are closed" in run.json()["detail"]
    assert client.post(f"{API}/versions/{frozen['id']}/freeze", headers=auth(keys["other"])).status_code == 404


def test_sealing_needs_an_admin_and_a_frozen_cell_and_happens_once(client, keys, frozen):
    assert client.post(f"{API}/cells/{PICK_PLACE_CELL}/seal", headers=auth(keys["agent"])).status_code == 403
    unfrozen = client.post(f"{API}/cells/mw.drawer-open.stock.k0/seal", headers=auth(keys["admin"]))
    assert unfrozen.status_code == 409 and "no frozen version" in unfrozen.json()["detail"]
    sealed = client.post(f"{API}/cells/{PICK_PLACE_CELL}/seal", headers=auth(keys["admin"]))
    assert sealed.status_code == 202
    run = sealed.json()
    assert run["kind"] == "sealed" and run["seeds"] == list(range(1, 51)) and run["version"] == frozen["id"]
    assert run["episodes"] is None and run["successes"] is None
    again = client.post(f"{API}/cells/{PICK_PLACE_CELL}/seal", headers=auth(keys["admin"]))
    assert again.status_code == 409 and "evaluated once" in again.json()["detail"]


def finish(sessions, count: int) -> None:
    for _ in range(count):
        job = queue.claim(sessions, "w", 30)
        assert queue.record_result(sessions, job, {
            "success": job.seed % 2 == 0, "exit_reason": "success" if job.seed % 2 == 0 else "returned",
            "steps": 10, "sim_time": 0.1, "wall_time": 1.0, "calls": {"by_call": {"eef": 1}}, "error": MARKER,
            "output": MARKER, "trace": [{"call": "eef", "result": MARKER}], "environment": {}, "timing": {}})


def get_routes(app) -> list[str]:
    """Every GET route, including those of included routers (pages too, which the schema leaves out)."""
    paths = set()

    def walk(routes, prefix=""):
        for route in routes:
            if hasattr(route, "original_router"):  # how this FastAPI version keeps an included router
                walk(route.original_router.routes, prefix + route.include_context.prefix)
            elif isinstance(route, APIRoute) and "GET" in route.methods:
                paths.add(prefix + route.path)

    walk(app.routes)
    paths |= {path for path, item in app.openapi()["paths"].items() if "get" in item}
    return sorted(paths)


def fill(path: str, ids: dict) -> str:
    return re.sub(r"\{(\w+)(:path)?\}", lambda m: str(ids.get(m.group(1), "1")), path)


def test_no_route_reveals_an_outcome_before_the_band_completes(client, keys, frozen, sessions):
    run = client.post(f"{API}/cells/{PICK_PLACE_CELL}/seal", headers=auth(keys["admin"])).json()
    finish(sessions, 25)
    ids = {"cell_id": PICK_PLACE_CELL, "run_id": run["id"], "version_id": frozen["id"], "seed": 2,
           "task_id": "mw.pick-place", "sha256": "0" * 64, "path": "pack.json"}
    probed = 0
    for key in (keys["admin"], keys["agent"]):
        for route in get_routes(client.app):
            response = client.get(fill(route, ids), headers=auth(key))
            probed += 1
            body = response.text
            assert MARKER not in body, route
            assert '"success":true' not in body.replace(" ", ""), route
            assert '"exit_reason":"success"' not in body.replace(" ", ""), route
    assert probed >= 2 * 20
    mid = client.get(f"{API}/runs/{run['id']}", headers=auth(keys["agent"])).json()
    assert (mid["finished"], mid["total"], mid["counts"]) == (25, 50, {"finished": 25, "total": 50})
    assert mid["successes"] is None and mid["episodes"] is None
    assert client.get(f"{API}/runs/{run['id']}/episodes/2", headers=auth(keys["admin"])).status_code == 404
    board = client.get(f"{API}/leaderboard", headers=auth(keys["admin"])).json()
    (row,) = [c for c in board["cells"] if c["cell"] == PICK_PLACE_CELL]
    assert row["sealed_state"] == "running" and row["successes"] is None and board["table"] == []


def test_the_result_is_released_at_once_when_the_band_completes(client, keys, frozen, sessions):
    run = client.post(f"{API}/cells/{PICK_PLACE_CELL}/seal", headers=auth(keys["admin"])).json()
    finish(sessions, 50)
    released = client.get(f"{API}/runs/{run['id']}", headers=auth(keys["agent"])).json()
    assert released["state"] == "done" and released["successes"] == 25 and len(released["episodes"]) == 50
    episode = client.get(f"{API}/runs/{run['id']}/episodes/2", headers=auth(keys["agent"])).json()
    assert episode["success"] is True and episode["output"] == MARKER
    board = client.get(f"{API}/leaderboard", headers=auth(keys["agent"])).json()
    (row,) = board["cells"]  # an agent sees its own cells only
    assert row["sealed_state"] == "released" and row["success_rate"] == 0.5
    assert board["table"] == [{"suite": "metaworld", "axis": "stock", "arm": "k0", "cells": 1,
                               "macro_success": 0.5, "successes": 25, "episodes": 50}]
    csv = client.get(f"{API}/leaderboard.csv", headers=auth(keys["admin"])).text
    assert f"{PICK_PLACE_CELL},metaworld,mw.pick-place,stock,k0,released,1,25,50,0.5" in csv
