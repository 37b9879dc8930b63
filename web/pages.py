"""The dashboard: server-rendered pages over the same services, keys, roles and scope as the HTTP API.

Sign in with an API key (kept in an HttpOnly, SameSite=Strict cookie, Secure over https); an agent key
sees only its cells and everything else is a 404 page, as in the API; admin pages are 403 to agents.
Sealed outcomes never appear before the band completes (see web/run_pages.py). The browser gets plain
HTML, a stylesheet and one small script from /static; charts are SVG drawn here."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Form, Query, Request
from fastapi.responses import FileResponse, RedirectResponse, Response

from server.auth.service import authenticate
from core.blobs import BlobStore
from server.catalog import brief, service as catalog
from server.errors import Forbidden, NotFound
from server.leaderboard import service as leaderboard
from server.packs import service as packs
from server.params import MAX_INT, RowId
from server.programs import service as programs
from server.runs import service as runs
from server.runs.visibility import shows_dev_success, visible_run
from server.catalog import development
from server.runs import monitoring
from server.agents import service as agent_sessions
from web import admin_pages, agent_pages, charts, run_pages, startframes
from web.access import COOKIE, COOKIE_MAX_AGE, acting, page, safe_next, same_origin, signed_in
from web.common import VersionNumbers, live_events, progress, run_attrs, runs_table, seeds_text
from web.highlight import code_block, diff_block
from web.html import (Safe, badge, definition, esc, form, link, page as html_page, percent, section, short, table,
                      when)

router = APIRouter(include_in_schema=False)
router.include_router(run_pages.router)
router.include_router(admin_pages.router)
router.include_router(agent_pages.router)

STATIC = Path(__file__).resolve().parent / "static"
STATIC_TYPES = {".css": "text/css; charset=utf-8", ".js": "text/javascript; charset=utf-8", ".svg": "image/svg+xml"}
SEALED_STATES = {"released": "good", "running": "sealed", "frozen": "running", "not frozen": "idle"}


def _blobs(request: Request) -> BlobStore:
    return BlobStore(request.app.state.settings.data_dir)


# --- static files and signing in -----------------------------------------------------------------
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


# --- overview ------------------------------------------------------------------------------------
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
            body += section("Your cells", _cells_table(session, principal, cells))
        body += section("Recent runs", runs_table(recent, numbers))
        return html_page("Overview", body, principal, active="/", events=live_events(recent))


# --- catalog -------------------------------------------------------------------------------------
def _start_frame_img(task_id: str, axis: str, size: int = 160) -> Safe:
    src = f"/tasks/{task_id}/axes/{axis}/start.png"
    return Safe(f'<figure class="start"><a href="{esc(src)}"><img src="{esc(src)}" width="{size}" height="{size}" '
                f'loading="lazy" alt="start frame of {esc(task_id)} ({esc(axis)})"></a>'
                f'<figcaption>{esc(axis)}</figcaption></figure>')


@router.get("/suites")
@page
def suites_page(request: Request):
    with signed_in(request) as (session, principal):
        tasks = catalog.list_tasks(session, principal)
        cells = catalog.list_cells(session, principal)
        by_suite = defaultdict(list)
        for task in tasks:
            by_suite[(task.suite.id, task.suite.name, task.suite.description)].append(task)
        body = Safe("")
        for (suite_id, name, description), members in sorted(by_suite.items()):
            rows = []
            for task in members:
                axes = startframes.axes(task, cells)
                frames = Safe('<div class="frames">' + "".join(_start_frame_img(task.id, a) for a in axes) + "</div>") \
                    if axes else Safe('<span class="muted">no cell of yours</span>')
                rows.append([link(f"/tasks/{task.id}", task.id), task.intent, task.horizon,
                             sum(1 for c in cells if c.task_id == task.id), frames])
            body += section(f"{name}", table(["task", "intent", "horizon", "cells", "start frame per axis"], rows,
                                             cls="tasks"), note=description)
        body += Safe('<p class="note">Start frames: the scene camera on the first development seed of each axis.</p>')
        return html_page("Suites and tasks", body, principal, active="/suites")


@router.get("/tasks/{task_id}")
@page
def task_page(task_id: str, request: Request):
    with signed_in(request) as (session, principal):
        task = catalog.get_task(session, task_id, principal)
        cells = [c for c in catalog.list_cells(session, principal) if c.task_id == task.id]
        axes = startframes.axes(task, cells)
        internals = [("backend", task.suite.backend), ("environment", task.env_name)] if principal.is_admin else []
        facts = definition([("suite", task.suite.name), *internals, ("intent", task.intent),
                            ("horizon", f"{task.horizon} control steps"), ("cameras", ", ".join(task.cameras))])
        body = Safe(f'<div class="card">{facts}</div>')
        if axes:
            figures = []
            for axis, spec in axes.items():
                intents = sorted({c.intent for c in cells if c.axis == axis})
                figures.append(Safe(f'<div class="axis">{_start_frame_img(task.id, axis, 256)}'
                                    f'<p>{esc(" / ".join(intents))}</p><p class="note">seed {spec.seed}'
                                    f'{esc(", layout " + spec.scene["layout"]) if spec.scene.get("layout") else ""}'
                                    f'{esc(", rewarded " + spec.env_name) if spec.env_name != task.env_name and principal.is_admin else ""}'
                                    f'</p></div>'))
            body += section("Start frame per axis", Safe('<div class="axes">' + "".join(figures) + "</div>"))
        body += section("Cells", _cells_table(session, principal, cells))
        body += section("Notes", Safe(f'<pre class="output">{esc(task.notes)}</pre>'))
        return html_page(task.id, body, principal, active="/suites",
                         crumbs=[("/suites", "suites"), ("", task.id)])


@router.get("/tasks/{task_id}/axes/{axis}/start.png")
@page
def start_frame(task_id: str, axis: str, request: Request):
    with signed_in(request) as (session, principal):
        task = catalog.get_task(session, task_id, principal)
        specs = startframes.axes(task, catalog.list_cells(session, principal))
        if axis not in specs:
            raise NotFound(f"task {task_id!r} has no axis {axis!r}")
    try:
        path = startframes.start_frame(request.app.state.settings.data_dir, task_id, axis, specs)
    except startframes.RenderFailed as exc:
        return Response(str(exc), status_code=503, media_type="text/plain")
    return FileResponse(path, media_type="image/png", headers={"Cache-Control": "private, max-age=86400"})


def _cells_table(session, principal, cells) -> Safe:
    results = {r.cell: r for r in leaderboard.cell_results(session, principal)}
    rows = []
    for cell in cells:
        r = results.get(cell.id)
        state = r.sealed_state if r else "not frozen"
        rows.append([link(f"/cells/{cell.id}", cell.id), link(f"/tasks/{cell.task_id}", cell.task_id), cell.axis,
                     cell.arm, r.versions if r else 0, f"v{r.frozen_version}" if r and r.frozen_version else "-",
                     badge(state, SEALED_STATES.get(state, "")),
                     f"{r.successes}/{r.episodes}" if r and r.successes is not None else "-"])
    return table(["cell", "task", "axis", "arm", "versions", "frozen", "sealed", "sealed success"], rows, cls="cells")


@router.get("/cells")
@page
def cells_page(request: Request):
    with signed_in(request) as (session, principal):
        cells = catalog.list_cells(session, principal)
        return html_page("Cells", _cells_table(session, principal, cells), principal, active="/cells")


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
        body += section("Development", _dev_form(cell, versions), anchor="develop") if cell.frozen_version_id is None \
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
            body += section("Packs", Safe('<p class="muted">'
                                          + ("This cell's arm gets no demonstrations." if cell.arm == "k0" else
                                             "No demonstrations have been uploaded for this task yet.") + "</p>"),
                            anchor="packs")
        sessions = agent_sessions.list_sessions(session, principal, cell.id)
        agent_body = agent_pages.sessions_table(sessions)
        if principal.is_admin and cell.frozen_version_id is None and not any(a.state in ("queued", "running")
                                                                             for a in sessions):
            agent_body += agent_pages.start_form(cell.id)
        body += section("Agent sessions", agent_body, anchor="agents",
                        note="A fresh agent per session, developing this cell through its tools until it freezes.")
        body += section("Brief", Safe(f'<details><summary>What this cell\'s agent is told</summary>'
                                      f'<pre class="output">{esc(brief.render(cell, cell_packs))}</pre></details>'),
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


def _dev_form(cell, versions, chosen=None) -> Safe:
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
    shown = shows_dev_success(principal, cell)
    tallies: dict[int, list[int]] = defaultdict(lambda: [0, 0])
    for run in cell_runs:
        if run.kind == "dev":
            for e in run.episodes:
                if e.state == "done":
                    tallies[run.version_id][0] += bool(e.success) if shown else 0
                    tallies[run.version_id][1] += 1
    rows = []
    for v in reversed(versions):
        ok, n = tallies.get(v.id, (0, 0))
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


# --- program versions ----------------------------------------------------------------------------
@router.get("/versions/{version_id}")
@page
def version_page(version_id: RowId, request: Request):
    with signed_in(request) as (session, principal):
        version = programs.get_version(session, principal, version_id)
        cell = catalog.get_cell(session, principal, version.cell_id)
        siblings = programs.list_versions(session, principal, cell.id)
        previous = next((v for v in reversed(siblings) if v.number < version.number), None)
        check = version.check or {}
        facts = definition([
            ("cell", link(f"/cells/{cell.id}", cell.id)), ("number", f"v{version.number} of {len(siblings)}"),
            ("name", Safe(f"<code>{esc(cell.id)}@{version.number}</code> (id {version.id})")),
            ("sha256", Safe(f"<code>{esc(version.sha256)}</code>")), ("size", f"{version.size} bytes"),
            ("submitted", when(version.created_at)),
            ("static check", badge("passed", "good") if check.get("ok") else badge("refused", "bad")),
            ("frozen", badge("this version is frozen", "sealed") if cell.frozen_version_id == version.id else "no"),
        ])
        body = Safe(f'<div class="card">{facts}</div>')
        violations = check.get("violations") or []
        if violations:
            body += section("Static check", table(["line", "column", "what"], [
                [v.get("line"), v.get("col", v.get("column")), v.get("message", v.get("reason", json.dumps(v)))]
                for v in violations]))
        provenance = check.get("provenance") or {}
        if provenance:
            body += section("Provenance", table(["constant", "where it came from"],
                                                [[k, v] for k, v in sorted(provenance.items())], cls="compact"),
                            note="The program's own PROVENANCE dict (audited, never read by the program).")
        if previous is not None:
            body += section(f"Changes from v{previous.number}",
                            diff_block(previous.source, version.source, f"v{previous.number}", f"v{version.number}"),
                            anchor="diff")
        if cell.frozen_version_id is None:
            body += section("Run it", _dev_form(cell, siblings, chosen=version.id))
        body += section("Source", code_block(version.source), anchor="source")
        mine = [r for r in runs.list_runs(session, principal, cell.id, 200) if r.version_id == version.id]
        body += section("Runs of this version", runs_table(mine, VersionNumbers(session, principal), show_cell=False))
        return html_page(f"{cell.id} v{version.number}", body, principal, active="/cells",
                         crumbs=[("/cells", "cells"), (f"/cells/{cell.id}", cell.id), ("", f"v{version.number}")],
                         events=live_events(mine))


# --- packs ---------------------------------------------------------------------------------------
def _pack_json(blobs, pack, path: str):
    try:
        return json.loads(packs.pack_file(blobs, pack, path))
    except NotFound:
        return None


def _flat(values) -> list[float]:
    return [float(v[0]) if isinstance(v, list) else float(v) for v in values]


@router.get("/cells/{cell_id}/packs/{sha256}")
@page
def pack_page(cell_id: str, sha256: str, request: Request):
    with signed_in(request) as (session, principal):
        pack = packs.pack_for(session, principal, cell_id, sha256)
        position = next(p for p, candidate in packs.cell_packs_for(session, principal, cell_id) if candidate.id == pack.id)
        steps = pack.demonstration.steps
    blobs = _blobs(request)
    meta = _pack_json(blobs, pack, "pack.json") or {}
    files = f"/api/v1/cells/{cell_id}/packs/{pack.sha256}/files/"
    facts = definition([
        ("cell", link(f"/cells/{cell_id}", cell_id)), ("position", f"pack {position}"), ("variant", pack.variant),
        ("sha256", Safe(f"<code>{esc(pack.sha256)}</code>")), ("builder", pack.builder),
        ("steps", f"{steps} (control period {meta.get('control_period_s', '?')} s)"),
        ("intent", meta.get("intent", "")), ("download", link(f"/api/v1/cells/{cell_id}/packs/{pack.sha256}", "zip")),
    ])
    body = Safe(f'<div class="card">{facts}</div>')
    cameras = meta.get("cameras") or []
    keyframes = meta.get("keyframes") or []
    if keyframes:
        rows = []
        for kf in keyframes:
            state = kf.get("state") or {}
            summary = "; ".join(
                f"{arm}: eef {', '.join(f'{x:.3f}' for x in s.get('eef_pos', []))}"
                + (f", jaw {s['gripper_width']:.3f} m" if isinstance(s.get("gripper_width"), (int, float)) else "")
                for arm, s in sorted(state.items()))
            images = "".join(
                f'<a href="{esc(files + kf["views"][cam])}"><img src="{esc(files + kf["views"][cam])}" width="112" '
                f'height="112" loading="lazy" alt="{esc(cam)} at step {esc(kf.get("t"))}"></a>'
                for cam in cameras if cam in (kf.get("views") or {}))
            rows.append([kf.get("t"), kf.get("time_s", "-"), ", ".join(kf.get("selected_by") or []) or "-",
                         summary or "-", Safe(f'<div class="views">{images}</div>')])
        body += section("Keyframes", table(["step", "time (s)", "selected by", "state", " · ".join(cameras)], rows,
                                           cls="keyframes"), anchor="keyframes",
                        note="Every camera view at each keyframe: first and last step, gripper sign transitions, "
                             "heading breaks of the smoothed end-effector velocity.")
    events = (_pack_json(blobs, pack, "events.json") or {}).get("events") if meta.get("events") else None
    if events is not None:
        rows = [[e.get("t"), e.get("time_s"), e.get("arm"), badge(e.get("kind"), "good" if e.get("kind") == "open" else "running"),
                 e.get("command_before"), e.get("command_after"), e.get("width_before", "-"), e.get("width_after", "-"),
                 charts.sparkline(e.get("width_signal") or [], mark=(e.get("t", 0) - e.get("width_signal_from_t", 0)))
                 if e.get("width_signal") else "-"] for e in events]
        body += section("Gripper events", table(["step", "time (s)", "arm", "kind", "command before", "command after",
                                                 "width before (m)", "width after (m)", "width signal"], rows),
                        anchor="events")
    state_path = _pack_json(blobs, pack, "state_path.json") if meta.get("state_path") else None
    if state_path:
        times = state_path.get("time_s") or []
        markers = [(e.get("time_s", 0), f"{e.get('arm')} {e.get('kind')} at step {e.get('t')}") for e in events or []]
        plots = []
        for arm, columns in sorted((state_path.get("arms") or {}).items()):
            pos = columns.get("eef_pos") or []
            if pos:
                series = [(f"{arm} {axis}", [(t, p[i]) for t, p in zip(times, pos)]) for i, axis in enumerate("xyz")]
                plots.append(charts.line_chart(series, title=f"{arm}: end-effector position (m, base frame)",
                                               xlabel="time (s)", markers=markers))
                plots.append(charts.line_chart([(f"{arm} path", [(p[0], p[1]) for p in pos])],
                                               title=f"{arm}: path seen from above (x, y in m)", equal=True,
                                               points=True, width=360, height=260))
            width = columns.get("gripper_width")
            if width:
                plots.append(charts.line_chart([(f"{arm} jaw", list(zip(times, _flat(width))))],
                                               title=f"{arm}: jaw width (m)", xlabel="time (s)", markers=markers,
                                               ymin=0.0))
        body += section("Trajectory and gripper", Safe('<div class="plots">' + "".join(plots) + "</div>"),
                        anchor="plots", note=f"The state path at every {state_path.get('stride')}th step; dashed lines "
                                             "mark the gripper events.")
    strips = meta.get("strips") or []
    if strips:
        figures = []
        for strip in strips:
            event = (events or [])[strip["event"]] if events and strip["event"] < len(events) else {}
            label = f"event {strip['event']}: {event.get('arm', '')} {event.get('kind', '')} at step {event.get('t', '?')}"
            images = "".join(f'<figure><img src="{esc(files + path)}" loading="lazy" alt="{esc(cam)} strip">'
                             f'<figcaption>{esc(cam)}</figcaption></figure>' for cam, path in sorted(strip["views"].items()))
            figures.append(f'<div class="strip"><h3>{esc(label)}</h3><p class="note">steps '
                           f'{esc(", ".join(map(str, strip.get("steps", []))))}</p>{images}</div>')
        body += section("Frame strips", Safe("".join(figures)), anchor="strips",
                        note="Frames spanning about 1.5 s around each gripper event, per camera.")
    arrays = meta.get("arrays") or {}
    if arrays:
        body += section("Arrays", table(["file", "arm", "signal", "units", "shape"],
                                        [[link(files + path, path), a.get("arm"), a.get("signal"), a.get("units"),
                                          "x".join(map(str, a.get("shape", [])))] for path, a in sorted(arrays.items())]))
    actions = meta.get("actions") or {}
    if actions:
        body += section("Action stream", definition([
            ("file", link(files + actions.get("file", "actions.npy"), actions.get("file", "actions.npy"))),
            ("shape", " x ".join(map(str, actions.get("shape", [])))), ("components", ", ".join(actions.get("components") or []))]))
    return html_page(f"Pack {position} of {cell_id}", body, principal, active="/cells",
                     crumbs=[("/cells", "cells"), (f"/cells/{cell_id}", cell_id), ("", f"pack {short(pack.sha256)}")])


# --- leaderboard ---------------------------------------------------------------------------------
def development_curves(cells: list[dict]) -> dict[str, list[tuple[int, float]]]:
    """Per arm, the mean development success of each cell's current program at version k (the paper's
    Fig. 4a): a version without development episodes keeps its predecessor's rate, a cell past its last
    version keeps its final one, and a cell none of whose versions up to k was run yet does not count."""
    by_arm = defaultdict(list)
    for c in cells:
        tallies = {int(k): v for k, v in (c.get("dev_success_by_version") or {}).items() if v and v[1]}
        if tallies:
            by_arm[c["arm"]].append(tallies)
    if not by_arm:
        return {}
    last = max(max(t) for rows in by_arm.values() for t in rows)
    curves = {}
    for arm, rows in sorted(by_arm.items()):
        points = []
        for k in range(1, last + 1):
            rates = []
            for tallies in rows:
                measured = [v for v in tallies if v <= k]
                if measured:
                    successes, episodes = tallies[max(measured)]
                    rates.append(successes / episodes)
            if rates:
                points.append((k, sum(rates) / len(rates)))
        curves[arm] = points
    return curves


@router.get("/leaderboard")
@page
def leaderboard_page(request: Request):
    with signed_in(request) as (session, principal):
        board = leaderboard.leaderboard(session, principal)
    table_rows = board["table"]
    body = Safe("")
    if table_rows:
        body += section("Sealed success by suite, axis and arm", table(
            ["suite", "axis", "arm", "cells", "macro success", "episodes"],
            [[r["suite"], r["axis"], r["arm"], r["cells"], percent(r["macro_success"]),
              f'{r["successes"]}/{r["episodes"]}'] for r in table_rows]),
            note="Macro-averaged over the released cells of each group. Only complete sealed bands count.")
        charts_html = []
        for suite in sorted({r["suite"] for r in table_rows}):
            rows = [r for r in table_rows if r["suite"] == suite]
            axes = sorted({r["axis"] for r in rows}, key=lambda a: ("stock", "pos", "task").index(a)
                          if a in ("stock", "pos", "task") else 9)
            arms = sorted({r["arm"] for r in rows})
            values = {(r["axis"], r["arm"]): r["macro_success"] for r in rows}
            labels = {(r["axis"], r["arm"]): f'{r["successes"]}/{r["episodes"]}' for r in rows}
            charts_html.append(charts.grouped_bars(axes, arms, values, labels=labels,
                                                   title=f"{suite}: sealed success per axis"))
        body += section("Sealed success (as the paper's Fig. 3)", Safe('<div class="plots">' + "".join(charts_html)
                                                                        + "</div>"), anchor="bars")
    else:
        body += Safe('<p class="muted">No sealed band has been released yet.</p>')
    if board["paired"]:
        body += section("Paired comparisons", table(
            ["arm", "versus", "cells", "wins", "losses", "ties", "sealed successes"],
            [[p["arm"], p["versus"], p["cells"], p["wins"], p["losses"], p["ties"],
              f'{p["episodes"][0]} vs {p["episodes"][1]} of {p["episodes"][2]}'] for p in board["paired"]]),
            note="Per (task, axis) cell both arms have released: which one succeeded on more sealed episodes.")
    curves = development_curves(board["cells"])
    if curves:
        chart = charts.line_chart(list(curves.items()), title="Mean development success of the current program",
                                  xlabel="program version k", ymin=0.0, ymax=1.0, percent=True, points=True, step=True,
                                  integer_x=True, always_legend=True)
        body += section("Development efficiency (as the paper's Fig. 4a)", chart, anchor="development",
                        note="Each cell's current program at version k: a frozen cell keeps its final version.")
    if board["development"]:
        body += section("Development cost", table(
            ["arm", "cells", "median versions", "median dev episodes", "cells with a dev success",
             "median first success version", "median agent hours", "median output tokens"],
            [[d["arm"], d["cells"], d["median_versions"], d["median_dev_episodes"],
              d["cells_with_a_dev_success"] if d["cells_with_a_dev_success"] is not None else "-",
              d["median_first_success_version"] if d["median_first_success_version"] is not None else "-",
              d["median_agent_hours"] if d["median_agent_hours"] is not None else "-",
              d["median_output_tokens"] if d["median_output_tokens"] is not None else "-"]
             for d in board["development"]]))
    shown = [c for c in board["cells"] if c["versions"] or c["sealed_state"] != "not frozen"]
    body += section("Cells", table(
        ["cell", "sealed", "success", "versions", "dev episodes", "first dev success"],
        [[link(f"/cells/{c['cell']}", c["cell"]), badge(c["sealed_state"], SEALED_STATES.get(c["sealed_state"], "")),
          f'{c["successes"]}/{c["episodes"]} ({percent(c["success_rate"])})' if c["success_rate"] is not None else "-",
          c["versions"], c["dev_episodes"],
          f'v{c["first_dev_success_version"]}' if c["first_dev_success_version"] else "-"] for c in shown]),
        note="Cells with a version or a freeze. CSV: /api/v1/leaderboard.csv")
    return html_page("Leaderboard", body, principal, active="/leaderboard")
