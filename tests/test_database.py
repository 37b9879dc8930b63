"""core/database.py: sessions for reads, and the test of connections that sat idle."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select, text, update

from core import database
from core.database import ReadOnlySession, make_engine, readers_of, transaction
from core.models.catalog import Task
from tests.conftest import PG_SKIP, POSTGRES_URL


def test_a_session_for_reads_reads_and_refuses_every_write(sessions):
    readers = readers_of(sessions)
    with transaction(readers) as session:
        assert session.scalar(select(func.count()).select_from(Task)) > 0
        task = session.scalars(select(Task)).first()
    writes = [
        lambda session: session.execute(update(Task).values(notes="changed")),
        lambda session: session.execute(text("UPDATE tasks SET notes = 'changed'")),
        lambda session: session.merge(task) and session.flush(),
    ]
    for write in writes:
        with pytest.raises(ReadOnlySession), transaction(readers) as session:
            session.get(Task, task.id).notes = "changed"  # dirty: refused at the flush, if nothing else first
            write(session)
    with transaction(sessions) as session:
        assert session.scalar(select(func.count()).select_from(Task).where(Task.notes == "changed")) == 0


def test_get_requests_use_sessions_for_reads_and_the_others_do_not(client, keys):
    used = []
    for name in ("sessions", "readers"):
        factory = getattr(client.app.state, name)
        setattr(client.app.state, name, lambda factory=factory, name=name: used.append(name) or factory())
    headers = {"Authorization": f"Bearer {keys['agent']}"}
    assert client.get("/api/v1/runs", headers=headers).status_code == 200
    assert used == ["readers"]
    response = client.post("/api/v1/cells/mw.pick-place.stock.k0/versions", headers=headers,
                           json={"source": "def run(api):\n    api.eef()\n"})
    assert response.status_code == 201, response.text
    assert used == ["readers", "sessions"]


@pytest.mark.skipif(PG_SKIP is not None, reason=PG_SKIP or "")
@pytest.mark.parametrize("tested_after", [0.0, 3600.0])
def test_a_connection_dropped_while_idle_is_replaced_once_it_has_been_idle_long_enough(monkeypatch, tested_after):
    monkeypatch.setattr(database, "TEST_IDLE_SECONDS", tested_after)
    engine, admin = make_engine(POSTGRES_URL, pool_size=1), make_engine(POSTGRES_URL)
    try:
        with engine.connect() as connection:
            first = connection.scalar(text("SELECT pg_backend_pid()"))
        with admin.connect() as connection:  # the server drops the pooled connection while it sits idle
            assert connection.scalar(text("SELECT pg_terminate_backend(:pid)"), {"pid": first})
        if tested_after:  # not idle long enough to be tested: the dead connection is handed out
            with pytest.raises(Exception, match="terminat|closed|connection"), engine.connect() as connection:
                connection.scalar(text("SELECT pg_backend_pid()"))
            return
        with engine.connect() as connection:
            assert connection.scalar(text("SELECT pg_backend_pid()")) != first
    finally:
        engine.dispose()
        admin.dispose()
