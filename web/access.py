"""Who is looking at a page: the same key, roles and scope as the HTTP API (the `encore_key` cookie set
at sign-in, or an Authorization header), and what a page does when the answer is no one or not allowed."""

from __future__ import annotations

import functools
import inspect
from collections.abc import Iterator
from contextlib import contextmanager
from urllib.parse import quote, urlsplit

from fastapi import Request
from fastapi.responses import RedirectResponse
from sqlalchemy.orm import Session

from server.auth.service import Principal, authenticate
from server.dependencies import presented_key
from server.errors import DomainError, Forbidden
from web.html import error_page

COOKIE = "encore_key"
COOKIE_MAX_AGE = 30 * 24 * 3600


class SignInRequired(Exception):
    """No key, or a key that no longer authenticates."""


def principal_of(request: Request, session: Session) -> Principal | None:
    key = presented_key(request)
    return authenticate(session, key) if key else None


@contextmanager
def signed_in(request: Request, *, admin: bool = False) -> Iterator[tuple[Session, Principal]]:
    """A read-only session and the caller; anonymous callers are sent to sign in, agents away from
    admin pages (403, as the API's admin routes)."""
    with request.app.state.sessions() as session:
        principal = principal_of(request, session)
        if principal is None:
            raise SignInRequired()
        if admin and not principal.is_admin:
            raise Forbidden("this page needs an admin key")
        request.state.principal = principal
        yield session, principal


@contextmanager
def acting(request: Request) -> Iterator[tuple[Session, Principal]]:
    """A session that commits before the response (a form's POST) and the caller, from this origin only."""
    same_origin(request)
    with request.app.state.sessions() as session, session.begin():
        principal = principal_of(request, session)
        if principal is None:
            raise SignInRequired()
        request.state.principal = principal
        yield session, principal


def same_origin(request: Request) -> None:
    """Forms post only from the dashboard itself (the cookie is SameSite=Strict as well)."""
    origin = request.headers.get("origin") or request.headers.get("referer")
    if origin and origin != "null":
        parts = urlsplit(origin)
        if parts.netloc and parts.netloc != request.headers.get("host", request.url.netloc):
            raise Forbidden("cross-site form posts are refused")


def safe_next(target: str | None) -> str:
    """Only a path on this server (never //host or a scheme) to go to after signing in."""
    if not target or not target.startswith("/") or target.startswith("//") or "\\" in target:
        return "/"
    return target


def page(handler):
    """Wrap a page handler: sign-in redirects and domain errors become pages, not JSON."""

    @functools.wraps(handler)
    def wrapper(*args, **kwargs):
        request: Request = kwargs["request"]
        try:
            return handler(*args, **kwargs)
        except SignInRequired:
            target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
            response = RedirectResponse(f"/signin?next={quote(target, safe='/')}", status_code=303)
            if presented_key(request):  # a revoked or wrong key in the cookie: drop it
                response.delete_cookie(COOKIE, path="/")
            return response
        except DomainError as exc:
            return error_page(exc.status_code, exc.message, getattr(request.state, "principal", None))

    assert not inspect.iscoroutinefunction(handler), "page handlers are sync (they run in the threadpool)"
    return wrapper
