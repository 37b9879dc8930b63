"""Signing in and out with an API key, the static files, and the overview page."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Form, Query, Request
from fastapi.responses import FileResponse, RedirectResponse, Response

from server.auth.service import authenticate
from server.catalog import service as catalog
from server.runs import monitoring
from server.runs import service as runs
from web.access import COOKIE, COOKIE_MAX_AGE, page, safe_next, same_origin, signed_in
from web.common import VersionNumbers, cells_table, live_events, runs_table
from web.html import Safe, esc, page as html_page, section

router = APIRouter(include_in_schema=False)

STATIC = Path(__file__).resolve().parent / "static"
STATIC_TYPES = {".css": "text/css; charset=utf-8", ".js": "text/javascript; charset=utf-8", ".svg": "image/svg+xml"}


@router.get("/static/{name}")
def static_file(name: str):
    path = STATIC / name
    if "/" in name or name.startswith(".") or path.suffix not in STATIC_TYPES or not path.is_file():
        return Response("not found", status_code=404, media_type="text/plain")
    return FileResponse(path, media_type=STATIC_TYPES[path.suffix], headers={"Cache-Control": "max-age=300"})


def _signin_page(target: str, error: str = "", status: int = 200):
    message = f'<p class="error">{esc(error)}</p>' if error else ""
    body = Safe(
        f'<div class="card narrow">{message}'
        '<form method="post" action="/signin" class="signin">'
        '<label for="key">API key</label>'
        '<input id="key" name="key" type="password" autocomplete="current-password" required '
        'placeholder="enc_..." spellcheck="false">'
        f'<input type="hidden" name="next" value="{esc(target)}">'
        '<button type="submit">Sign in</button></form>'
        '<p class="note">An admin key sees everything; an agent key sees only its cells, exactly as through the '
        'HTTP API. The key is kept in an HttpOnly cookie for this site only.</p></div>')
    return html_page("Sign in", body, None, status=status)


@router.get("/signin")
@page
def signin_form(request: Request, target: Annotated[str, Query(alias="next")] = "/"):
    return _signin_page(safe_next(target))


@router.post("/signin")
@page
def signin(request: Request, key: Annotated[str, Form()] = "", target: Annotated[str, Form(alias="next")] = "/"):
    same_origin(request)
    key = key.strip()
    with request.app.state.sessions() as session:
        principal = authenticate(session, key) if key else None
    if principal is None:
        return _signin_page(safe_next(target), "That key is not valid (or was revoked).", status=401)
    response = RedirectResponse(safe_next(target), status_code=303)
    response.set_cookie(COOKIE, key, max_age=COOKIE_MAX_AGE, path="/", httponly=True, samesite="strict",
                        secure=request.url.scheme == "https")
    return response


@router.post("/signout")
@page
def signout(request: Request):
    same_origin(request)
    response = RedirectResponse("/signin", status_code=303)
    response.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict", secure=request.url.scheme == "https")
    return response


@router.get("/")
@page
def overview(request: Request):
    with signed_in(request) as (session, principal):
        cells = catalog.list_cells(session, principal)
        recent = runs.list_runs(session, principal, None, 12)
        numbers = VersionNumbers(session, principal)
        active = [r for r in recent if r.finished_at is None]
        cards = [("cells", len(cells), "/cells"), ("tasks", len(catalog.list_tasks(session, principal)), "/suites"),
                 ("runs in progress", len(active), "/runs")]
        if principal.is_admin:
            counts = monitoring.queue_counts(session)
            cards += [("workers", len(monitoring.workers(session)), "/workers"),
                      ("episodes queued", sum(c.get("queued", 0) for c in counts.values()), "/workers"),
                      ("episodes running", sum(c.get("leased", 0) for c in counts.values()), "/workers")]
        body = Safe('<div class="cards">' + "".join(
            f'<a class="stat" href="{href}"><b>{esc(n)}</b><span>{esc(label)}</span></a>' for label, n, href in cards)
            + "</div>")
        if not principal.is_admin:
            body += section("Your cells", cells_table(session, principal, cells))
        body += section("Recent runs", runs_table(recent, numbers))
        return html_page("Overview", body, principal, active="/", events=live_events(recent))


