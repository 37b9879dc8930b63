"""A sync API request is one thread hop (server/routing.py): the caller's authentication, the endpoint, its
response read from the rows and the commit run in one worker thread, on SQLite and PostgreSQL; what fails
there commits nothing; every route that opens a session is built that way."""

from __future__ import annotations

import inspect

import anyio.to_thread
import pytest
from fastapi import APIRouter
from fastapi.testclient import TestClient
from pydantic import BaseModel, ConfigDict
from sqlalchemy import event, select

from core.models.auth import ApiKey
from core.models.runs import Run
from server.app import API_PREFIX, create_app
from server.auth.service import create_key
from server.catalog import development
from server.dependencies import AdminDep, SessionDep, get_session
from server.errors import Invalid
from server.routing import OneThreadRoute
from tests.conftest import PICK_PLACE_CELL, auth
from tests.test_bad_numbers import routes

PROGRAM = "def run(api):\n    api.eef()\n"


class VersionNumber(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    number: int


class RunWithVersion(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    version: VersionNumber  # Run.version is a lazy relationship: loaded only while the session is open


def probe_router() -> APIRouter:
    router = APIRouter(prefix=f"{API_PREFIX}/probe", route_class=OneThreadRoute)

    @router.post("/write-then-refuse", status_code=201)
    def write_then_refuse(session: SessionDep, principal: AdminDep):
        create_key(session, "agent", [PICK_PLACE_CELL], name="never committed")
        session.flush()
        raise Invalid("refused after a write")

    @router.get("/runs/{run_id}", response_model=RunWithVersion)
    def run_as_row(run_id: int, session: SessionDep, principal: AdminDep):
        return session.get(Run, run_id)  # the ORM row itself, its version not loaded

    return router


@pytest.fixture
def probed(settings, sessions):
    app = create_app(settings, sessions)
    app.include_router(probe_router())
    with TestClient(app) as client:
        yield client


@pytest.fixture
def hops(monkeypatch):
    """The worker-thread hops each request makes (FastAPI's, Starlette's and ours all go through anyio)."""
    counted = []
    run_sync = anyio.to_thread.run_sync

    async def counting(function, *args, **kwargs):
        counted.append(getattr(function, "__name__", repr(function)))
        return await run_sync(function, *args, **kwargs)

    monkeypatch.setattr(anyio.to_thread, "run_sync", counting)
    return counted


def dev_run(client, key: str, source: str = PROGRAM) -> dict:
    version = client.post(f"{API_PREFIX}/cells/{PICK_PLACE_CELL}/versions", json={"source": source}, headers=auth(key))
    assert version.status_code == 201, version.text
    run = client.post(f"{API_PREFIX}/versions/{version.json()['ref']}/runs", json={"seeds": [51]}, headers=auth(key))
    assert run.status_code == 202, run.text
    return run.json()


def test_each_request_is_one_thread_hop_whatever_its_answer(probed, keys, hops):
    run = dev_run(probed, keys["agent"])
    requests = [  # (method, path, key, expected status)
        ("GET", f"/runs/{run['id']}", "agent", 200),
        ("GET", f"/runs/{run['id']}/episodes/51", "agent", 200),
        ("GET", f"/runs/{run['id']}/episodes/53", "agent", 404),  # not a seed of the run
        ("GET", f"/runs/{run['id']}", "other", 404),  # another cell's run
        ("GET", f"/runs/{run['id']}", None, 401),
        ("GET", "/keys", "agent", 403),
        ("GET", f"/cells/{PICK_PLACE_CELL}/brief", "agent", 200),
        ("POST", f"/versions/{run['version_ref']}/runs", "agent", 202),
        ("POST", "/probe/write-then-refuse", "admin", 422),
    ]
    for method, path, key, expected in requests:
        hops.clear()
        response = probed.request(method, API_PREFIX + path, headers=auth(keys[key]) if key else {},
                                  json={"seeds": [52]} if method == "POST" else None)
        assert response.status_code == expected, (path, response.text)
        assert len(hops) == 1, f"{method} {path} took {len(hops)} thread hops: {hops}"


def test_what_fails_in_the_thread_commits_nothing(probed, keys, sessions):
    response = probed.post(f"{API_PREFIX}/probe/write-then-refuse", headers=auth(keys["admin"]))
    assert response.status_code == 422 and response.json()["detail"] == "refused after a write"
    with sessions() as session:
        assert session.scalar(select(ApiKey).where(ApiKey.name == "never committed")) is None


def statements_of(probed, path: str, key: str):
    """The response to GET `path` and the SQL statements it ran."""
    statements = []
    engine = probed.app.state.sessions.kw["bind"]
    listener = lambda _conn, _cursor, statement, *_: statements.append(statement)  # noqa: E731
    event.listen(engine, "before_cursor_execute", listener)
    try:
        return probed.get(f"{API_PREFIX}{path}", headers=auth(key)), statements
    finally:
        event.remove(engine, "before_cursor_execute", listener)


def test_a_status_read_is_two_statements(probed, keys):
    run = dev_run(probed, keys["agent"])
    response, statements = statements_of(probed, f"/runs/{run['id']}", keys["agent"])
    assert response.status_code == 200 and response.json()["episodes"][0]["seed"] == 51
    assert len(statements) == 2, statements  # the caller's key and cells; the run with its episodes


def test_an_episode_read_is_two_statements(probed, keys):
    run = dev_run(probed, keys["agent"])
    response, statements = statements_of(probed, f"/runs/{run['id']}/episodes/51", keys["agent"])
    assert response.status_code == 200 and response.json()["seed"] == 51
    assert len(statements) == 2, statements  # the caller's key and cells; the episode with its run and cell


def test_a_list_of_runs_is_three_statements_however_long_and_reads_no_trace(probed, keys):
    made = [dev_run(probed, keys["agent"], f"{PROGRAM}# version {i}\n") for i in range(4)]  # a version each
    response, statements = statements_of(probed, "/runs", keys["agent"])
    assert response.status_code == 200 and [r["id"] for r in response.json()] == [r["id"] for r in reversed(made)]
    assert len(statements) == 3, statements  # the key; the runs with their versions and cells; their episodes
    assert not [s for s in statements if "episodes.trace" in s or "episodes.output" in s], statements


@pytest.mark.parametrize("who", ["admin", "agent"])
def test_the_leaderboard_is_a_few_statements_for_the_whole_catalog(probed, keys, who):
    dev_run(probed, keys["agent"])
    catalog = probed.get(f"{API_PREFIX}/cells", headers=auth(keys["admin"])).json()
    assert len(catalog) > 100  # the built-in catalog's hundreds of cells
    response, statements = statements_of(probed, "/leaderboard", keys[who])
    assert response.status_code == 200 and len(response.json()["cells"]) == (1 if who == "agent" else len(catalog))
    # the key; the cells; their runs, the runs' episodes, the version numbers and the agent sessions
    assert len(statements) <= 6, statements


def test_the_cell_list_is_a_few_statements_for_the_whole_catalog(probed, keys, monkeypatch):
    dev_run(probed, keys["agent"])
    response, statements = statements_of(probed, "/cells", keys["admin"])
    assert response.status_code == 200 and len(response.json()) > 100
    assert len(statements) <= 4, statements  # the key; the cells; development episodes (used, queued); versions
    mine = next(cell["development"] for cell in response.json() if cell["id"] == PICK_PLACE_CELL)
    assert (mine["episodes"]["used"], mine["versions"]["used"], mine["queued"]) == (1, 1, 1)
    monkeypatch.setattr(development, "MAX_NAMED_CELLS", 10)  # counted over every cell instead of those named
    assert statements_of(probed, "/cells", keys["admin"])[0].json() == response.json()


def test_a_response_of_rows_is_read_before_its_session_closes(probed, keys):
    run = dev_run(probed, keys["agent"])
    response = probed.get(f"{API_PREFIX}/probe/runs/{run['id']}", headers=auth(keys["admin"]))
    assert response.status_code == 200, response.text
    assert response.json() == {"id": run["id"], "version": {"number": int(run["version_ref"].split("@")[1])}}


def test_every_sync_api_route_with_a_session_is_one_thread(settings, sessions):
    app = create_app(settings, sessions)

    def opens_a_session(dependant) -> bool:
        return dependant.call is get_session or any(opens_a_session(d) for d in dependant.dependencies)

    multi_hop = [f"{method} {path}" for method, path, route in routes(app) if path.startswith(API_PREFIX)
                 and opens_a_session(route.dependant) and not inspect.iscoroutinefunction(route.endpoint)]
    assert not multi_hop, f"sync routes that take a session outside OneThreadRoute: {multi_hop}"
    one_thread = [route for _, path, route in routes(app) if getattr(route, "sync_endpoint", None)]
    assert len(one_thread) >= 30
