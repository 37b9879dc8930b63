"""HTML for the dashboard without a template engine: every dynamic value passes through `esc` (or is
built from pieces that did) and is marked `Safe`; the page shell, tables, badges and formatting."""

from __future__ import annotations

import html
from datetime import datetime, timezone

from fastapi.responses import HTMLResponse

from server.auth.service import Principal

# No asset comes from outside the server; scripts only from /static; styles from /static and the
# inline style attributes of bars and plots.
CSP = ("default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data:; "
       "media-src 'self'; connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
       "frame-ancestors 'none'")
HEADERS = {"Content-Security-Policy": CSP, "X-Content-Type-Options": "nosniff", "Referrer-Policy": "same-origin",
           "Cache-Control": "no-store"}


class Safe(str):
    """Text that is already HTML; what is added to it is escaped unless it is Safe too."""

    def __add__(self, other):
        return Safe(str.__add__(self, esc(other)))

    def __radd__(self, other):
        return Safe(str.__add__(esc(other), self))


def esc(value) -> Safe:
    if isinstance(value, Safe):
        return value
    return Safe(html.escape("" if value is None else str(value), quote=True))


def join(parts, sep: str = "") -> Safe:
    return Safe(sep.join(esc(p) for p in parts))


def link(href: str, text) -> Safe:
    return Safe(f'<a href="{esc(href)}">{esc(text)}</a>')


def badge(text, kind: str = "") -> Safe:
    return Safe(f'<span class="badge {esc(kind)}">{esc(text)}</span>')


def outcome_badge(success: bool | None, state: str) -> Safe:
    if state == "failed":
        return badge("infrastructure", "bad")
    if state != "done":
        return badge(state, "running" if state == "leased" else "idle")
    if success is None:  # finished, but whether it succeeded is not this caller's to see
        return badge("finished", "")
    return badge("success", "good") if success else badge("failure", "bad")


def table(headers: list, rows: list[list], cls: str = "", row_attrs: list[str] | None = None,
          attrs: str = "") -> Safe:
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = []
    for i, row in enumerate(rows):
        extra = f" {row_attrs[i]}" if row_attrs else ""
        body.append(f"<tr{extra}>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>")
    if not rows:
        body.append(f'<tr><td colspan="{len(headers)}" class="muted">nothing yet</td></tr>')
    return Safe(f'<table class="{esc(cls)}" {attrs}><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>')


def definition(items: list[tuple[str, object]]) -> Safe:
    return Safe('<dl class="facts">' + "".join(f"<dt>{esc(k)}</dt><dd>{esc(v)}</dd>" for k, v in items) + "</dl>")


def section(title: str, body, anchor: str = "", note=None) -> Safe:
    ident = f' id="{esc(anchor)}"' if anchor else ""
    extra = f'<p class="note">{esc(note)}</p>' if note else ""
    return Safe(f'<section{ident}><h2>{esc(title)}</h2>{extra}{esc(body)}</section>')


def bar(fraction: float, label="", kind: str = "") -> Safe:
    width = max(0.0, min(1.0, fraction)) * 100
    return Safe(f'<span class="meter {esc(kind)}" title="{esc(label)}"><span style="width:{width:.1f}%"></span></span>')


def form(action: str, body, button: str, confirm: str | None = None, cls: str = "") -> Safe:
    confirmation = f' data-confirm="{esc(confirm)}"' if confirm else ""
    return Safe(f'<form method="post" action="{esc(action)}" class="{esc(cls)}"{confirmation}>{esc(body)}'
                f'<button type="submit">{esc(button)}</button></form>')


def when(moment: datetime | None) -> Safe:
    if moment is None:
        return Safe('<span class="muted">-</span>')
    moment = moment.astimezone(timezone.utc)
    return Safe(f'<time datetime="{moment.isoformat()}">{moment.strftime("%Y-%m-%d %H:%M:%S")} UTC</time>')


def ago(moment: datetime | None, now: datetime | None = None) -> str:
    if moment is None:
        return "-"
    seconds = ((now or datetime.now(timezone.utc)) - moment).total_seconds()
    if seconds < 0:
        return f"in {_span(-seconds)}"
    return f"{_span(seconds)} ago"


def _span(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    if seconds < 172800:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.0f} d"


def number(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def percent(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}%"


def short(sha: str | None, n: int = 12) -> str:
    return (sha or "")[:n]


NAV = [("/", "Overview"), ("/suites", "Suites"), ("/cells", "Cells"), ("/runs", "Runs"), ("/agent-sessions", "Agents"),
       ("/leaderboard", "Leaderboard")]
ADMIN_NAV = [("/workers", "Workers"), ("/jail", "Jail")]
ON = ' class="on"'


def who(principal: Principal) -> str:
    if principal.is_admin:
        return f"admin key #{principal.key_id}"
    cells = len(principal.cell_ids)
    return f"{principal.role} key #{principal.key_id} ({cells} cell{'s' if cells != 1 else ''})"


def page(title: str, body, principal: Principal | None = None, *, status: int = 200, active: str = "",
         crumbs: list[tuple[str, str]] | None = None, events: list[str] | None = None) -> HTMLResponse:
    """A whole page; `events` are server-sent event streams the page's script follows (live runs)."""
    if events:
        body = Safe(f'<div data-events="{esc(",".join(events))}">{esc(body)}</div>')
    nav = ""
    if principal is not None:
        items = NAV + (ADMIN_NAV if principal.is_admin else [])
        links = "".join(f'<a href="{href}"{ON if href == active else ""}>{label}</a>' for href, label in items)
        nav = (f'<nav class="top"><a class="brand" href="/">Encore</a>{links}<span class="spacer"></span>'
               f'<span class="who">{esc(who(principal))}</span>'
               f'<form method="post" action="/signout" class="inline"><button type="submit" class="link">'
               f'sign out</button></form></nav>')
    else:
        nav = '<nav class="top"><a class="brand" href="/">Encore</a><span class="spacer"></span></nav>'
    trail = ""
    if crumbs:
        trail = '<p class="crumbs">' + " / ".join(
            f'<a href="{esc(href)}">{esc(text)}</a>' if href else esc(text) for href, text in crumbs) + "</p>"
    document = (
        '<!doctype html><html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{esc(title)} · Encore</title>"
        '<link rel="stylesheet" href="/static/dashboard.css">'
        '<link rel="icon" href="/static/favicon.svg" type="image/svg+xml">'
        '<script src="/static/dashboard.js" defer></script></head>'
        f"<body>{nav}<main>{trail}<h1>{esc(title)}</h1>{esc(body)}</main></body></html>"
    )
    return HTMLResponse(document, status_code=status, headers=HEADERS)


def error_page(status: int, message: str, principal: Principal | None = None) -> HTMLResponse:
    titles = {401: "Sign in needed", 403: "Not allowed", 404: "Not found", 409: "Conflict", 422: "Not accepted"}
    body = Safe(f'<p class="error">{esc(message)}</p><p><a href="/">Back to the overview</a></p>')
    return page(titles.get(status, "Error"), body, principal, status=status)
