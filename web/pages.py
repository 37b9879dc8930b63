"""The dashboard: server-rendered pages over the same services, keys, roles and scope as the HTTP API.

Sign in with an API key (kept in an HttpOnly, SameSite=Strict cookie, Secure over https); an agent key
sees only its cells and everything else is a 404 page, as in the API; admin pages are 403 to agents.
Sealed outcomes never appear before the band completes (server/runs/visibility.py decides; pages only
render). The browser gets plain HTML, a stylesheet and one small script from /static; charts are SVG
drawn here. One module per topic; this one assembles their routes."""

from __future__ import annotations

from fastapi import APIRouter

from web import (admin_pages, agent_pages, catalog_pages, cell_pages, leaderboard_pages, pack_pages, rig_pages,
                 run_pages, session_pages, version_pages)

TOPICS = (session_pages, catalog_pages, cell_pages, version_pages, pack_pages, run_pages, leaderboard_pages,
          agent_pages, admin_pages, rig_pages)

router = APIRouter(include_in_schema=False)
for topic in TOPICS:
    router.include_router(topic.router)
