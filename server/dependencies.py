"""Request-scoped dependencies: a database session per request, and the caller's identity.

The API's sync endpoints get both in one worker thread through server.routing.OneThreadRoute
(in_one_thread); the dependencies below serve the async endpoints."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from typing import Annotated, TypeVar

import anyio
import anyio.to_thread
from fastapi import Depends, Request, Security
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from core.database import transaction
from server.auth.service import Principal, authenticate
from server.errors import Forbidden, Unauthorized

T = TypeVar("T")


async def get_session(request: Request) -> AsyncIterator[Session]:
    """One transaction per request. Used as SessionDep (scope "function"): it commits when the route
    returns and before the response is sent, so a 2xx always means committed and a failed commit is an error.

    A request first takes one of the app's database slots, waiting on the event loop, not on a thread:
    with as many threads as slots and more (server/app.py), a request holding a session, and perhaps
    SQLite's write lock, always gets the next thread it needs, so the others wait milliseconds for it
    instead of holding every thread while it waits for one (the stall of issue 18)."""
    async with request.app.state.database_slots:
        session = request.app.state.sessions()
        try:
            yield session
        except BaseException:
            with anyio.CancelScope(shield=True):
                await _outside_the_limit(_abandon, session)
            raise
        await _outside_the_limit(_finish, session)


async def in_one_thread(request: Request, work: Callable[[Session], T], reads: bool = False) -> T:
    """`work(session)` and its commit in one worker thread, after a database slot (as get_session); with
    `reads`, in a session for reads (core.database.readers_of)."""
    sessions = request.app.state.readers if reads else request.app.state.sessions
    async with request.app.state.database_slots:
        return await anyio.to_thread.run_sync(_committed, sessions, work)


def _committed(sessions, work: Callable[[Session], T]) -> T:
    with transaction(sessions) as session:
        return work(session)


def _finish(session: Session) -> None:
    try:
        session.commit()
    finally:
        session.close()


def _abandon(session: Session) -> None:
    session.rollback()
    session.close()


async def _outside_the_limit(finish, session: Session) -> None:
    # A limiter of its own, as FastAPI's for a dependency's exit: ending a transaction never waits for a thread.
    await anyio.to_thread.run_sync(finish, session, limiter=anyio.CapacityLimiter(1))


def presented_key(request: Request) -> str | None:
    header = request.headers.get("authorization", "")
    if header.lower().startswith("bearer "):
        return header[7:].strip()
    return request.headers.get("x-api-key") or request.cookies.get("encore_key")


SessionDep = Annotated[Session, Depends(get_session, scope="function")]


BEARER = HTTPBearer(auto_error=False, description="an Encore API key (admin or agent)")


def caller(request: Request, session: Session, *, admin: bool = False) -> Principal:
    """The caller, from `Authorization: Bearer <key>` (the document's security scheme), an X-API-Key
    header or the dashboard's cookie; with `admin`, only an admin."""
    key = presented_key(request)
    if not key:
        raise Unauthorized("missing API key: send it as 'Authorization: Bearer <key>'")
    principal = authenticate(session, key)
    if principal is None:
        raise Unauthorized("invalid or revoked API key")
    if admin and not principal.is_admin:
        raise Forbidden("this needs an admin key")
    return principal


def get_principal(request: Request, session: SessionDep,
                  _bearer: Annotated[HTTPAuthorizationCredentials | None, Security(BEARER)] = None) -> Principal:
    return caller(request, session)


def get_admin(request: Request, session: SessionDep,
              _bearer: Annotated[HTTPAuthorizationCredentials | None, Security(BEARER)] = None) -> Principal:
    return caller(request, session, admin=True)


PrincipalDep = Annotated[Principal, Depends(get_principal)]
AdminDep = Annotated[Principal, Depends(get_admin)]
