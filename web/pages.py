from __future__ import annotations

import html

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse

from server.catalog import service as catalog

router = APIRouter(include_in_schema=False)

PAGE = """<!doctype html><html><head><meta charset="utf-8"><title>Encore</title>
<style>body{{font:15px system-ui,sans-serif;margin:2rem auto;max-width:60rem;color:#222}}
table{{border-collapse:collapse}}td,th{{padding:.3rem .8rem;border-bottom:1px solid #ddd;text-align:left}}</style>
</head><body><h1>Encore</h1>
<p>Sandboxed evaluation of robot policy programs. HTTP API reference: <a href="/docs">/docs</a>.</p>
<h2>Built-in tasks</h2><table><tr><th>task</th><th>backend</th><th>intent</th><th>horizon</th></tr>{rows}</table>
</body></html>"""


@router.get("/", response_class=HTMLResponse)
def index(request: Request):
    with request.app.state.sessions() as session:
        tasks = catalog.list_tasks(session)
        rows = "".join(
            f"<tr><td>{html.escape(t.id)}</td><td>{html.escape(t.suite.backend)}</td>"
            f"<td>{html.escape(t.intent)}</td><td>{t.horizon}</td></tr>"
            for t in tasks
        )
    return PAGE.format(rows=rows)
