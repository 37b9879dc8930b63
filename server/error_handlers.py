"""Answers for errors that no route turned into a domain error. Every integer a route takes is bounded
(server/params.py), so the database should never see one it cannot store; if one slips through anyway it
is still the caller's mistake: 422. Anything else is a JSON 500 that tells nothing of the server's
insides (the traceback goes to the server's log only)."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError, StatementError

log = logging.getLogger("encore.http")


def install(app: FastAPI) -> None:
    app.add_exception_handler(OverflowError, out_of_range)
    app.add_exception_handler(StatementError, out_of_range)
    app.add_exception_handler(Exception, internal_error)


async def out_of_range(_request: Request, exc: Exception):
    # SQLite's driver refuses ints over 64 bits with OverflowError while binding (SQLAlchemy may wrap it);
    # PostgreSQL's "integer out of range" is a DataError.
    if isinstance(exc, (OverflowError, DataError)) or isinstance(getattr(exc, "orig", None), OverflowError):
        return JSONResponse(status_code=422, content={"detail": "a number in the request is out of range"})
    raise exc  # not the caller's: the catch-all below answers, and the error is logged


async def internal_error(_request: Request, _exc: Exception):
    """Starlette calls this for any unhandled exception, logs it, and sends this answer."""
    return JSONResponse(status_code=500, content={"detail": "internal error"})
