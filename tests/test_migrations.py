"""Upgrade to head on an empty database matches the models; downgrade to base leaves nothing."""

import uuid

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect

from core.database import Base, downgrade, make_engine, upgrade
from tests.conftest import PG_SKIP, create_postgres_schema, drop_postgres_schema


@pytest.fixture(params=["sqlite", "postgresql"])
def empty_database(request, tmp_path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'empty.db'}"
        return
    if PG_SKIP:
        pytest.skip(PG_SKIP)
    schema = f"encore_migration_{uuid.uuid4().hex[:8]}"
    yield create_postgres_schema(schema)
    drop_postgres_schema(schema)


def test_upgrade_matches_models_and_downgrade_removes_everything(empty_database):
    engine = make_engine(empty_database)
    upgrade(empty_database)
    with engine.connect() as connection:
        diff = compare_metadata(MigrationContext.configure(connection), Base.metadata)
        tables = set(inspect(connection).get_table_names())
    assert diff == []
    assert tables == set(Base.metadata.tables) | {"alembic_version"}

    downgrade(empty_database)
    with engine.connect() as connection:
        assert set(inspect(connection).get_table_names()) <= {"alembic_version"}

    upgrade(empty_database)  # and back up again, from base
    with engine.connect() as connection:
        assert set(inspect(connection).get_table_names()) >= set(Base.metadata.tables)
    engine.dispose()
