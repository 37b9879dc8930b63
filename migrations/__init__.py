"""Alembic migrations (run by `encore serve` and `encore migrate`)."""
