"""Path and query parameters that routes share, bounded so that the OpenAPI document says what is
accepted and no database is handed an integer it cannot store (out of range is a 422, never a 500).

Shared by every router: use RowId for an integer id in a path, Seed for a seed, VersionRef wherever a
program version is named, rather than a bare `int`.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query

MAX_INT = 2**31 - 1  # PostgreSQL's INTEGER; SQLite's is wider
VERSION_REF_PATTERN = r"^([1-9][0-9]{0,9}|[A-Za-z0-9._-]{1,96}@[1-9][0-9]{0,9})$"

RowId = Annotated[int, Path(ge=1, le=MAX_INT, description="an id")]
Seed = Annotated[int, Path(ge=0, le=MAX_INT, description="a seed of the run")]
VersionRef = Annotated[str, Path(
    pattern=VERSION_REF_PATTERN, examples=["mw.pick-place.stock.k0@1", "17"],
    description="a program version: CELL@NUMBER (its number in its cell, as `submit` returns it) or its global id")]
Limit = Annotated[int, Query(ge=1, le=200, description="at most this many, newest first")]
