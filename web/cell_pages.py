"""A cell's page (its facts, sealed band, development form, versions, runs, packs, agent sessions and
brief) and the actions taken from it: a development run, a freeze, the sealed evaluation."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Form, Request
from fastapi.responses import RedirectResponse

from server.agents import service as agent_sessions
from server.catalog import brief, development, service as catalog
from server.errors import Forbidden, NotFound
from server.leaderboard import service as leaderboard
from server.packs import service as packs
from server.params import MAX_INT, RowId
from server.programs import service as programs
from server.runs import service as runs
from server.runs.visibility import shows_dev_success, visible_run
from web import agent_pages
from web.access import acting, page, signed_in
from web.common import VersionNumbers, progress, run_attrs, runs_table, seeds_text
from web.html import Safe, badge, definition, esc, form, link, page as html_page, section, short, table, when

router = APIRouter(include_in_schema=False)


@router.get("/cells/{cell_id}")
@page
def cell_page(cell_id: str, request: Request):
    with signed_in(request) as (session, principal):
        cell = catalog.get_cell(session, principal, cell_id)
        cell_packs = packs.cell_packs_for(session, principal, cell.id)
        versions = programs.list_versions(session, principal, cell.id)
        cell_runs = runs.list_runs(session, principal, cell.id, 200)
        numbers = VersionNumbers(session, principal)
        sealed = next((r for r in cell_runs if r.kind == "sealed"), None)
        frozen = next((v for v in versions if v.id == cell.frozen_version_id), None)

        facts = [("task", link(f"/tasks/{cell.task_id}", cell.task_id)), ("axis", cell.axis), ("arm", cell.arm),
                 ("intent", cell.intent), ("development seeds", f"{cell.dev_seed_lo}-{cell.dev_seed_hi}")]
        if principal.is_admin:
            facts.append(("sealed seeds", f"{cell.sealed_seed_lo}-{cell.sealed_seed_hi}"))
        facts += [("budgets", ", ".join(f"{k} {v}" for k, v in sorted((cell.budgets or {}).items()))),
                  ("development left", _development_text(development.development(session, cell))),
                  ("frozen", Safe(f"{link(f'/versions/{frozen.id}', f'v{frozen.number}')} at {when(cell.frozen_at)}")
                   if frozen else "not yet")]
        body = Safe(f'<div class="card">{definition(facts)}</div>')
        body += section("Sealed evaluation", _sealed_band(cell, sealed, frozen, principal), anchor="sealed")
        body += section("Development", dev_form(cell, versions), anchor="develop") if cell.frozen_version_id is None \
            else Safe("")
        body += section("Versions", _versions_table(cell, versions, cell_runs, principal), anchor="versions")
        dev_runs = [r for r in cell_runs if r.kind == "dev"]
        body += section("Development runs", runs_table(dev_runs, numbers, show_cell=False), anchor="runs")
        pack_rows = [[position, link(f"/cells/{cell.id}/packs/{p.sha256}", short(p.sha256, 16)), p.variant,
                      p.demonstration.steps, f"{p.size / 1024:.0f} KiB",
                      link(f"/api/v1/cells/{cell.id}/packs/{p.sha256}", "zip")] for position, p in cell_packs]
        if cell_packs:
            body += section("Packs", table(["#", "pack", "variant", "steps", "size", "download"], pack_rows),
                            anchor="packs", note="One per demonstration; each opens its keyframes, events and plots.")
        else:
            state = packs.packs_state(session, cell)
            note = ("This cell's arm gets no demonstrations." if not cell.demo_tasks else
                    "Its packs are being built: a worker is recording this task's demonstrations; development "
                    "runs wait for them." if state == "building" else
                    "Building its packs failed (the Workers page says why); a restart of the server tries again."
                    if state == "failed" else "No demonstrations have been uploaded for this task yet.")
            body += section("Packs", Safe(f'<p class="muted">{esc(note)}</p>'), anchor="packs")
        sessions = agent_sessions.list_sessions(session, principal, cell.id)
        agent_body = agent_pages.sessions_table(sessions)
        if principal.is_admin and cell.frozen_version_id is None and not any(a.state in ("queued", "running")
                                                                             for a in sessions):
            agent_body += agent_pages.start_form(cell.id)
        body += section("Agent sessions", agent_body, anchor="agents",
                        note="A fresh agent per session, developing this cell through its tools until it freezes.")
        brief_text = brief.render(cell, cell_packs, packs.packs_state(session, cell), catalog.arms_of(session, cell))
        body += section("Brief", Safe(f'<details><summary>What this cell\'s agent is told</summary>'
                                      f'<pre class="output">{esc(brief_text)}</pre></details>'),
                        anchor="brief")
        events = [f"/events/cells/{cell.id}"] if any(r.finished_at is None for r in cell_runs) else None
        return html_page(cell.id, body, principal, active="/cells", crumbs=[("/cells", "cells"), ("", cell.id)],
                         events=events)


def _sealed_band(cell, sealed, frozen, principal) -> Safe:
    if sealed is not None:
        out = visible_run(principal, sealed)
        note = "" if sealed.finished_at else (
            '<p class="sealed-note">Until the whole band has finished only the number of finished episodes is '
            'shown; then every outcome is released at once.</p>')
        if cell.task.judge == "human":  # the rig: trial by trial, judged by a person (web/rig_pages.py)
            note += f'<p>{link(f"/cells/{cell.id}/trials", "Trials: the operator and the judge")}</p>'

        return Safe(f'<div class="card" {run_attrs(sealed, reload_when_done=True)}>'
                    f'<p>{link(f"/runs/{sealed.id}", f"run {sealed.id}")} on seeds {esc(seeds_text(sealed.seeds))}: '
                    f'{progress(out)}</p>{note}</div>')
    if frozen is None:
        return Safe('<p class="muted">Not frozen: the cell\'s agent has not chosen a version yet.</p>')
    if principal.is_admin:
        return Safe(f'<p>Frozen at v{frozen.number} (sha256 {esc(short(frozen.sha256, 16))}), not sealed yet.</p>') \
            + form(f"/cells/{cell.id}/seal", "", "Run the sealed evaluation",
                   confirm=f"Run v{frozen.number} on the whole sealed band? A cell is evaluated once.")
    return Safe(f'<p>Frozen at v{frozen.number}; an admin runs the sealed evaluation.</p>')


def dev_form(cell, versions, chosen=None) -> Safe:
    if not versions:
        return Safe('<p class="muted">No version yet: submit one with <code>encore submit FILE --cell '
                    f'{esc(cell.id)}</code> or POST /api/v1/cells/{esc(cell.id)}/versions.</p>')
    chosen = chosen or versions[-1].id
    options = "".join(f'<option value="{v.id}"{" selected" if v.id == chosen else ""}>v{v.number} '
                      f'({esc(short(v.sha256, 8))})</option>' for v in reversed(versions))
    default = f"{cell.dev_seed_lo}-{min(cell.dev_seed_lo + 2, cell.dev_seed_hi)}"
    fields = Safe(f'<label>version <select name="version" id="run-version">{options}</select></label>'
                  f'<label>seeds <input name="seeds" id="run-seeds" value="{esc(default)}" size="12" '
                  f'placeholder="{cell.dev_seed_lo}-{cell.dev_seed_hi}"></label>')
    return form(f"/cells/{cell.id}/runs", fields, "Start a development run", cls="row") + Safe(
        f'<p class="note">Seeds of the development band {cell.dev_seed_lo}-{cell.dev_seed_hi}, like 51-55,60.</p>')


def _development_text(d: development.Development) -> str:
    return (f"{d.episodes.left} of {d.episodes.budget} episodes, {d.versions.left} of {d.versions.budget} versions; "
            f"{d.queued} waiting (at most {d.queue_cap}); success feedback {'on' if d.feedback else 'off'}")


def _versions_table(cell, versions, cell_runs, principal) -> Safe:
    """Versions with their development successes, where this caller may see them, else their episodes."""
    tallies = leaderboard.version_development(principal, cell, cell_runs)
    shown = shows_dev_success(principal, cell)
    rows = []
    for v in reversed(versions):
        ok, n = tallies.get(v.id, (None, 0))
        action = ""
        if cell.frozen_version_id is None:
            action = form(f"/versions/{v.id}/freeze", "", "freeze", cls="inline",
                          confirm=f"Freeze v{v.number}? The cell then takes no new versions or development runs.")
        elif v.id == cell.frozen_version_id:
            action = badge("frozen", "sealed")
        episodes = (f"{ok}/{n}" if shown else str(n)) if n else "-"
        rows.append([link(f"/versions/{v.id}", f"v{v.number}"), Safe(f"<code>{esc(cell.id)}@{v.number}</code>"),
                     Safe(f"<code>{esc(short(v.sha256, 16))}</code>"),
                     f"{v.size} B", badge("passed", "good") if v.check.get("ok") else badge("refused", "bad"),
                     episodes, when(v.created_at), action])
    return table(["version", "name", "sha256", "size", "static check", "dev successes" if shown else "dev episodes",
                  "submitted", ""], rows)


@router.post("/cells/{cell_id}/runs")
@page
def start_dev_run(cell_id: str, request: Request, version: Annotated[int, Form(ge=1, le=MAX_INT)],
                  seeds: Annotated[str, Form()] = ""):
    with acting(request) as (session, principal):
        cell = catalog.get_cell(session, principal, cell_id)
        chosen = programs.get_version(session, principal, version)
        if chosen.cell_id != cell.id:
            raise NotFound(f"program version {version} not found")
        run = runs.create_dev_run(session, principal, chosen.id, seeds.strip() or None)
        run_id = run.id
    return RedirectResponse(f"/runs/{run_id}", status_code=303)


@router.post("/versions/{version_id}/freeze")
@page
def freeze_version(version_id: RowId, request: Request):
    with acting(request) as (session, principal):
        version = programs.freeze(session, principal, version_id)
        cell_id = version.cell_id
    return RedirectResponse(f"/cells/{cell_id}#sealed", status_code=303)


@router.post("/cells/{cell_id}/seal")
@page
def seal_cell(cell_id: str, request: Request):
    with acting(request) as (session, principal):
        if not principal.is_admin:
            raise Forbidden("this needs an admin key")
        run = runs.create_sealed_run(session, principal, cell_id)
        run_id = run.id
    return RedirectResponse(f"/runs/{run_id}", status_code=303)
