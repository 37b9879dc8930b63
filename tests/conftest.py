"""Shared fixtures: a real database (SQLite file, and PostgreSQL where it runs), the real app, keys."""

from __future__ import annotations

import hashlib
import os
import shutil
import uuid
from pathlib import Path

import worker  # noqa: F401  (chooses headless rendering before any test imports mujoco)
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text

from server.app import create_app
from server.auth.service import create_key
from server.catalog.service import sync_builtin
from core.config import Settings
from core.database import Base, make_engine, make_sessionmaker, transaction, upgrade

POSTGRES_URL = os.environ.get("ENCORE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
PICK_PLACE_CELL = "mw.pick-place.stock.k0"


def postgres_unavailable() -> str | None:
    """Why PostgreSQL tests cannot run here, or None if they can."""
    try:
        import psycopg
    except ImportError:
        return "psycopg is not installed"
    try:
        with psycopg.connect(POSTGRES_URL.replace("+psycopg", ""), connect_timeout=3):
            return None
    except Exception as exc:
        return f"PostgreSQL is not reachable at {POSTGRES_URL}: {exc}"


PG_SKIP = postgres_unavailable()
DIALECTS = ["sqlite", pytest.param("postgresql", marks=pytest.mark.skipif(PG_SKIP is not None, reason=PG_SKIP or ""))]


def postgres_schema_url(schema: str) -> str:
    return f"{POSTGRES_URL}?options=-csearch_path%3D{schema}"


def create_postgres_schema(schema: str) -> str:
    engine = make_engine(POSTGRES_URL)
    with engine.begin() as connection:
        connection.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        connection.execute(text(f'CREATE SCHEMA "{schema}"'))
    engine.dispose()
    return postgres_schema_url(schema)


def drop_postgres_schema(schema: str) -> None:
    engine = make_engine(POSTGRES_URL)
    with engine.begin() as connection:
        connection.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
    engine.dispose()


@pytest.fixture(scope="session")
def migrated_sqlite(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("template") / "encore.db"
    upgrade(f"sqlite:///{path}")
    return path


@pytest.fixture(scope="session")
def migrated_postgres():
    if PG_SKIP:
        pytest.skip(PG_SKIP)
    schema = f"encore_test_{os.getpid()}_{uuid.uuid4().hex[:6]}"
    url = create_postgres_schema(schema)
    upgrade(url)
    yield url
    drop_postgres_schema(schema)


@pytest.fixture(params=DIALECTS)
def database_url(request, tmp_path) -> str:
    """A migrated, empty database holding the built-in catalog."""
    if request.param == "sqlite":
        path = tmp_path / "encore.db"
        shutil.copy(request.getfixturevalue("migrated_sqlite"), path)
        url = f"sqlite:///{path}"
    else:
        url = request.getfixturevalue("migrated_postgres")
        _truncate(url)
    with transaction(make_sessionmaker(make_engine(url))) as session:
        sync_builtin(session)
    return url


def _truncate(url: str) -> None:
    engine = make_engine(url)
    tables = ", ".join(f'"{t.name}"' for t in Base.metadata.sorted_tables)
    with engine.begin() as connection:
        connection.execute(text(f"TRUNCATE {tables} RESTART IDENTITY CASCADE"))
    engine.dispose()


@pytest.fixture
def sessions(database_url):
    engine = make_engine(database_url)
    yield make_sessionmaker(engine)
    engine.dispose()


@pytest.fixture
def settings(database_url, tmp_path) -> Settings:
    return Settings(data_dir=tmp_path / "data", database_url=database_url, workers=1, lease_seconds=30)


@pytest.fixture
def keys(sessions) -> dict[str, str]:
    with transaction(sessions) as session:
        _, admin = create_key(session, "admin", [])
        _, agent = create_key(session, "agent", [PICK_PLACE_CELL])
        _, other = create_key(session, "agent", ["mw.drawer-open.stock.k0"])
    return {"admin": admin, "agent": agent, "other": other}


@pytest.fixture
def client(settings, sessions):
    with TestClient(create_app(settings, sessions)) as test_client:
        yield test_client


def auth(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


@pytest.fixture
def run_jobs(settings):
    """Run the pending jobs (uploads, analysis runs) with a real worker loop, in-process: the worker's own
    claim and execution, as `encore worker` would. Returns how many it ran."""
    from worker.main import WorkerLoop

    loops = []

    def run() -> int:
        if not loops:
            loops.append(WorkerLoop(settings, "test-worker"))
        ran = 0
        while loops[0].step_job():
            ran += 1
        return ran

    yield run
    for loop in loops:
        loop.close()


@pytest.fixture
def job_done(client, run_jobs):
    """The job a 202 response started, after the worker ran it: GET /jobs/{id} as `key` sees it."""
    def done(response, key: str) -> dict:
        assert response.status_code == 202, response.text
        run_jobs()
        return client.get(f"/api/v1/jobs/{response.json()['id']}", headers=auth(key)).json()

    return done


@pytest.fixture(scope="session")
def runner():
    """The worker's episode runner (one zygote, reused across episodes as a worker does)."""
    from worker.episode import EpisodeRunner

    episode_runner = EpisodeRunner()
    yield episode_runner
    episode_runner.close()


def episode_spec(source: str, seed: int = 51, **budgets):
    from worker.episode import EpisodeSpec

    return EpisodeSpec(backend="metaworld", env_name="pick-place-v3", seed=seed, horizon=500,
                       cameras=["corner", "topview"], source=source,
                       sha256=hashlib.sha256(source.encode()).hexdigest(), budgets=budgets)


@pytest.fixture(scope="session")
def pick_place_demos(tmp_path_factory) -> Path:
    """Three scripted demonstrations of Meta-World pick-place, with images (small ones, for speed)."""
    from server.catalog.builtin import task_by_id
    from worker.demos.record import record

    path = tmp_path_factory.mktemp("demos") / "pick_place.hdf5"
    record(task_by_id("mw.pick-place"), 3, path, backend="metaworld", image_size=64)
    return path


@pytest.fixture
def example_source() -> str:
    return (EXAMPLES / "metaworld_pick_place.py").read_text()
