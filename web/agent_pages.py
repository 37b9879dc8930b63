"""Agent sessions: start one on a cell (admins), follow its turns, read its transcript and cost."""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import APIRouter, Form, Request
from fastapi.responses import RedirectResponse

from server.agents import service as agents
from core.models.agents import AgentSession
from server.errors import Forbidden
from server.params import MAX_INT, RowId
from web.access import acting, page, signed_in
from web.html import Safe, badge, definition, esc, form, link, number, page as html_page, section, table, when

router = APIRouter(include_in_schema=False)
STATE_BADGES = {"queued": "idle", "running": "running", "done": "good", "failed": "bad", "stopped": "idle"}
MAX_BLOCK_CHARS = 3000


def sessions_table(sessions: list[AgentSession]) -> Safe:
    rows = [[link(f"/agent-sessions/{a.id}", f"session {a.id}"), link(f"/cells/{a.cell_id}", a.cell_id), a.model,
             badge(a.state, STATE_BADGES.get(a.state, "")), a.stop_reason or "-", a.turns, a.versions_submitted,
             a.dev_episodes, a.output_tokens, number(a.cost_usd, 4) if a.cost_usd is not None else "-",
             when(a.started_at)] for a in sessions]
    if not rows:
        return Safe('<p class="muted">No agent sessions yet.</p>')
    return table(["session", "cell", "model", "state", "ended by", "turns", "versions", "episodes", "output tokens",
                  "cost (USD)", "started"], rows)


def start_form(cell_id: str) -> Safe:
    fields = Safe('<label>model <input name="model" size="24" placeholder="claude-sonnet-4-5" required></label>'
                  '<label>max development episodes <input name="max_dev_episodes" size="5" value="60"></label>'
                  '<label>max versions <input name="max_versions" size="4" value="10"></label>')
    return form(f"/cells/{cell_id}/agent-sessions", fields, "Start a fresh agent", cls="row")


@router.get("/agent-sessions")
@page
def sessions_page(request: Request):
    with signed_in(request) as (session, principal):
        body = section("Agent sessions", sessions_table(agents.list_sessions(session, principal)),
                       note="Each a fresh agent on one cell, with the same brief; the transcript is on its page.")
        return html_page("Agent sessions", body, principal, active="/agent-sessions")


@router.post("/cells/{cell_id}/agent-sessions")
@page
def start_session(cell_id: str, request: Request, model: Annotated[str, Form()],
                  max_dev_episodes: Annotated[int, Form(ge=1, le=MAX_INT)] = 60,
                  max_versions: Annotated[int, Form(ge=1, le=MAX_INT)] = 10):
    with acting(request) as (session, principal):
        if not principal.is_admin:
            raise Forbidden("starting an agent needs an admin key")
        agent = agents.create(session, principal, cell_id, model.strip(),
                              {"max_dev_episodes": max_dev_episodes, "max_versions": max_versions})
        session.flush()
        target = f"/agent-sessions/{agent.id}"
    return RedirectResponse(target, status_code=303)


@router.get("/agent-sessions/{session_id}")
@page
def session_page(session_id: RowId, request: Request):
    with signed_in(request) as (session, principal):
        agent = agents.get(session, principal, session_id)
        facts = [("cell", link(f"/cells/{agent.cell_id}", agent.cell_id)), ("model", agent.model),
                 ("state", badge(agent.state, STATE_BADGES.get(agent.state, ""))),
                 ("ended by", agent.stop_reason or "-"), ("error", agent.error or "-"),
                 ("turns / tool calls", f"{agent.turns} / {agent.tool_calls}"),
                 ("tokens", f"{agent.input_tokens} in, {agent.output_tokens} out, {agent.cache_read_tokens} cached"),
                 ("cost", f"{number(agent.cost_usd, 4)} USD" if agent.cost_usd is not None else "no price for this model"),
                 ("versions / episodes", f"{agent.versions_submitted} / {agent.dev_episodes}"),
                 ("frozen", link(f"/versions/{agent.frozen_version_id}", f"version {agent.frozen_version_id}")
                  if agent.frozen_version_id else "-"),
                 ("hours", number(agent.hours, 3) if agent.hours is not None else "-"),
                 ("limits", ", ".join(f"{k} {v}" for k, v in sorted(agent.limits.items()))),
                 ("started / finished", Safe(f"{when(agent.started_at)} / {when(agent.finished_at)}"))]
        body = Safe(f'<div class="card">{definition(facts)}</div>')
        body += section("Transcript", _transcript(agent.transcript or []),
                        note="What the agent was told and did, turn by turn (images noted by their size).")
        if agent.state in ("queued", "running"):
            body = Safe('<meta http-equiv="refresh" content="5">') + body
        return html_page(f"Agent session {agent.id}", body, principal, active="/agent-sessions",
                         crumbs=[("/agent-sessions", "agent sessions"), ("", f"session {agent.id}")])


def _transcript(messages: list[dict]) -> Safe:
    parts = []
    for index, message in enumerate(messages):
        blocks = "".join(_block(b) for b in message.get("content", []))
        usage = message.get("usage")
        note = f' <span class="muted">{esc(usage.get("output_tokens", 0))} output tokens</span>' if usage else ""
        parts.append(f'<div class="card"><p><strong>{index}. {esc(message.get("role"))}</strong>{note}</p>{blocks}</div>')
    return Safe("".join(parts) or '<p class="muted">Nothing yet.</p>')


def _block(block: dict) -> str:
    kind = block.get("type")
    if kind == "text":
        return f'<pre class="output">{esc(_clip(block.get("text", "")))}</pre>'
    if kind == "tool_use":
        return (f'<p>calls <code>{esc(block.get("name"))}</code></p>'
                f'<pre class="output">{esc(_clip(json.dumps(block.get("input"), indent=1)))}</pre>')
    if kind == "tool_result":
        inner = "".join(_block(b) for b in block.get("content", []))
        flag = " (error)" if block.get("is_error") else ""
        return f'<details><summary>result{esc(flag)}</summary>{inner}</details>'
    if kind == "image":
        return f'<p class="muted">[an image, {esc(block.get("bytes", 0))} bytes]</p>'
    return f'<pre class="output">{esc(_clip(json.dumps(block)))}</pre>'


def _clip(text: str) -> str:
    return text if len(text) <= MAX_BLOCK_CHARS else text[:MAX_BLOCK_CHARS] + f"\n[... {len(text) - MAX_BLOCK_CHARS} more]"
