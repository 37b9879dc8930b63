"""Engine, sessions and migrations. SQLite (WAL) is the embedded default; PostgreSQL works the same."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

from sqlalchemy import JSON, DateTime, MetaData, create_engine, event, exc
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.engine import Engine
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker
from sqlalchemy.types import TypeDecorator

# Stable constraint names make migrations portable between SQLite and PostgreSQL.
NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)


class UTCDateTime(TypeDecorator):
    """Timezone-aware UTC datetimes on every backend (SQLite stores them naive)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value, dialect):
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime given to a UTC column")
        return value.astimezone(timezone.utc)

    def process_result_value(self, value, dialect):
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=timezone.utc)
        return value


JSONDoc = JSON().with_variant(JSONB(), "postgresql")


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


def make_engine(url: str, pool_size: int | None = None, **options) -> Engine:
    """An engine; `pool_size` sizes its connection pool to the threads that use it (a server's), with
    POOL_OVERFLOW more for work outside them. SQLite is set up for concurrent writers (_sqlite_pragmas);
    another database's connection is tested before use only when it has sat idle (_test_if_idle)."""
    if pool_size is not None and url != "sqlite://" and ":memory:" not in url:
        options = {"pool_size": pool_size, "max_overflow": POOL_OVERFLOW, **options}
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"timeout": BUSY_SECONDS, "check_same_thread": False}, **options)
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    engine = create_engine(url, **options)
    event.listen(engine, "checkin", _note_idle)
    event.listen(engine, "checkout", _test_if_idle)
    return engine


POOL_OVERFLOW = 8
TEST_IDLE_SECONDS = 10.0
BUSY_SECONDS = 30  # how long a writer waits for SQLite's write lock; writers hold it for milliseconds


def _sqlite_pragmas(dbapi_connection, _record) -> None:
    """Concurrent writers on one file: WAL (readers never wait for the writer, nor it for them), one
    writer at a time waiting up to BUSY_SECONDS for the lock, and commits that do not fsync each time."""
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA synchronous=NORMAL")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute(f"PRAGMA busy_timeout={BUSY_SECONDS * 1000}")
    cursor.close()


def _note_idle(_dbapi_connection, record) -> None:
    record.info["idle_since"] = time.monotonic()


def _test_if_idle(dbapi_connection, record, _proxy) -> None:
    """A connection that sat unused for TEST_IDLE_SECONDS (the server may have dropped it meanwhile) is
    tested with a round trip before it is handed out, and replaced if dead (the pool retries on a
    DisconnectionError). One in steady use is not: under load that test was one round trip in five of a
    status read's."""
    idle_since = record.info.get("idle_since")
    if idle_since is None or time.monotonic() - idle_since < TEST_IDLE_SECONDS:
        return
    try:
        cursor = dbapi_connection.cursor()
        cursor.execute("SELECT 1")
        cursor.close()
        dbapi_connection.rollback()
    except Exception as error:  # whatever the driver raises for a connection that is gone
        raise exc.DisconnectionError(f"an idle connection was dead: {error}") from error


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def readers_of(factory: sessionmaker[Session]) -> sessionmaker[Session]:
    """Sessions on `factory`'s engine for work that only reads (a GET): its statements run outside a
    transaction (no BEGIN and COMMIT round trips; each one reads the database as it then is), and a write
    through one is refused."""
    readers = sessionmaker(factory.kw["bind"].execution_options(isolation_level="AUTOCOMMIT"),
                           expire_on_commit=False)
    event.listen(readers, "before_flush", _refuse_flush)
    event.listen(readers, "do_orm_execute", _refuse_writes)
    return readers


class ReadOnlySession(Exception):
    """A write through a session for reads (readers_of)."""


def _refuse_flush(_session, _flush_context, _instances) -> None:
    raise ReadOnlySession("a session for reads was asked to write")


def _refuse_writes(state) -> None:
    if not state.is_select:
        raise ReadOnlySession(f"a session for reads was asked to run {type(state.statement).__name__}")


@contextmanager
def transaction(factory: sessionmaker[Session]) -> Iterator[Session]:
    """A session that commits on success and rolls back on any exception."""
    with factory() as session, session.begin():
        yield session


def alembic_config(url: str):
    from alembic.config import Config

    import migrations

    config = Config()
    config.set_main_option("script_location", str(Path(migrations.__file__).parent))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def upgrade(url: str, revision: str = "head") -> None:
    from alembic import command

    command.upgrade(alembic_config(url), revision)


def downgrade(url: str, revision: str = "base") -> None:
    from alembic import command

    command.downgrade(alembic_config(url), revision)
