"""Encore's service: HTTP API, database, catalog, CLI."""
