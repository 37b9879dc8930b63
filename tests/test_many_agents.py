"""The service under many agents at once, on SQLite and PostgreSQL: a real uvicorn serving the app as
`encore serve` builds it (its own engine, its pool sized to its threads), and 48 agents released
together, each submitting versions and creating development runs and reading each run the moment the
202 arrives. No request may fail, time out or stall, and every run a response named must be there."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
from sqlalchemy import func, select

from core.database import transaction
from core.models.catalog import Cell, Suite, Task
from core.models.runs import Episode, Run
from server.app import create_app
from server.auth.service import create_key
from tests.conftest import auth
from tests.live import serve_in_thread

API = "/api/v1"
AGENTS = 48  # more than the server's threads: requests must queue, not starve the one holding the write lock
ROUNDS = 2
EXPECTED = {"submit": 201, "run": 202, "read": 200, "episode": 200}


def agent_keys(sessions) -> list[tuple[str, str]]:
    with transaction(sessions) as session:
        cells = session.scalars(select(Cell.id).join(Task).join(Suite).where(Suite.backend == "metaworld",
                                                                             Cell.dev_episode_budget > 0)
                                .order_by(Cell.id).limit(AGENTS)).all()
        assert len(cells) == AGENTS
        return [(cell, create_key(session, "agent", [cell])[1]) for cell in cells]


def act(url: str, cell: str, key: str, n: int, barrier: threading.Barrier) -> list[tuple[str, int | str]]:
    """One agent's rounds: what each request answered (a status, or the exception's name)."""
    outcomes = []
    with httpx.Client(base_url=url + API, headers=auth(key), timeout=20) as client:
        def call(name, method, path, **kwargs):
            try:
                response = client.request(method, path, **kwargs)
            except httpx.HTTPError as exc:
                outcomes.append((name, type(exc).__name__))
                return None
            outcomes.append((name, response.status_code) if response.status_code == EXPECTED[name]
                            else (name, f"{response.status_code} {response.text[:200]}"))
            return response.json() if response.status_code == EXPECTED[name] else None

        barrier.wait()
        for round_ in range(ROUNDS):
            version = call("submit", "POST", f"/cells/{cell}/versions",
                           json={"source": f"def run(api):\n    api.eef()  # agent {n}, round {round_}\n"})
            run = version and call("run", "POST", f"/versions/{version['ref']}/runs", json={"seeds": "51-52"})
            if run:
                call("read", "GET", f"/runs/{run['id']}")  # the 202 came: the run must be there
                call("episode", "GET", f"/runs/{run['id']}/episodes/51")
    return outcomes


def test_many_agents_create_runs_and_read_them_at_once(settings, sessions):
    keys = agent_keys(sessions)
    app = create_app(settings)
    barrier = threading.Barrier(AGENTS)
    started = time.monotonic()
    try:
        with serve_in_thread(app) as url, ThreadPoolExecutor(AGENTS) as pool:
            results = list(pool.map(lambda item: act(url, *item[1], item[0], barrier), enumerate(keys)))
    finally:
        app.state.sessions.kw["bind"].dispose()
    elapsed = time.monotonic() - started
    failed = [(cell, outcome) for (cell, _), outcomes in zip(keys, results) for outcome in outcomes
              if outcome[1] != EXPECTED[outcome[0]]]
    assert not failed, f"{len(failed)} failed requests, e.g. {failed[:5]}"
    assert all(len(outcomes) == 4 * ROUNDS for outcomes in results)
    with sessions() as session:
        assert session.scalar(select(func.count(Run.id)).where(Run.kind == "dev")) == AGENTS * ROUNDS
        assert session.scalar(select(func.count(Episode.id))) == AGENTS * ROUNDS * 2
    assert elapsed < 60, f"{AGENTS * ROUNDS * 4} requests took {elapsed:.0f} s: the service stalled"
