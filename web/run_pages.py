"""Runs, episodes, their media and their live progress (server-sent events).

Every view follows the API exactly (server/runs/visibility.py): a run's is `visible_run`, which for a
sealed run that has not finished holds only how many episodes finished (its episodes, their pages and
frames are 404 until the whole band is done); an episode's is `visible_episode`, which shows development
success, scene-camera videos and server internals only to whom they may be shown."""

from __future__ import annotations

import asyncio
import json
import time

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, PlainTextResponse, StreamingResponse

from sandbox.api_spec import CALLS
from core.blobs import FRAME_SUFFIX, FRAMES, MEDIA_CACHE, VIDEO_MEDIA_TYPE, VIDEO_SUFFIX, VIDEOS
from server.catalog import service as catalog
from server.errors import DomainError, NotFound
from server.params import RowId, Seed
from server.runs import service as runs
from core.models.runs import EpisodeState, Run
from server.runs.schemas import EpisodeDetail
from server.runs.visibility import released, visible_episode, visible_frame, visible_run
from web import charts
from web.access import SignInRequired, page, principal_of, signed_in
from web.common import VersionNumbers, blob_store, live_events, progress, run_attrs, runs_table, seeds_text
from web.rig_pages import initial_state_view
from web.html import Safe, badge, bar, definition, esc, link, number, outcome_badge, page as html_page, section, table, when

router = APIRouter(include_in_schema=False)

FAMILIES = {name: call.family for name, call in CALLS.items()}
EVENTS_POLL_SECONDS = 0.5
EVENTS_MAX_SECONDS = 600.0  # then the browser reconnects (retry below)
EVENTS_KEEPALIVE_SECONDS = 15.0


def _visible_episode(session, principal, run_id: int, seed: int):
    """The episode row, where GET /runs/{id}/episodes/{seed} would give it (404 while its band is sealed);
    what of it is shown is `visible_episode`'s."""
    episode = runs.get_episode(session, principal, run_id, seed)
    if not released(episode.run):
        raise NotFound(f"run {run_id} is sealed until its band completes")
    return episode


# --- pages ---------------------------------------------------------------------------------------
@router.get("/runs")
@page
def runs_page(request: Request):
    with signed_in(request) as (session, principal):
        listed = runs.list_runs(session, principal, None, 100)
        body = section("Recent runs", runs_table(listed, VersionNumbers(session, principal)),
                       note="Live: progress updates as episodes finish. A sealed run shows only how many have.")
        return html_page("Runs", body, principal, active="/runs", events=live_events(listed))


@router.get("/runs/{run_id}")
@page
def run_page(run_id: RowId, request: Request):
    with signed_in(request) as (session, principal):
        run = runs.get_run(session, principal, run_id)
        out = visible_run(principal, run)
        version_number = VersionNumbers(session, principal)(run.version_id)
        facts = definition([
            ("kind", badge("sealed", "sealed") if run.kind == "sealed" else badge("development", "dev")),
            ("cell", link(f"/cells/{run.cell_id}", run.cell_id)),
            ("version", link(f"/versions/{run.version_id}", f"v{version_number}")),
            ("seeds", seeds_text(run.seeds)),
            ("created", when(run.created_at)),
            ("finished", when(run.finished_at)),
        ])
        head = Safe(f'<div class="card" {run_attrs(run, reload_when_done=not released(run))}>{facts}'
                    f'<p>{progress(out)}</p></div>')
        if released(run):
            views = [visible_episode(principal, run, e) for e in run.episodes]
            body = head + section("Episodes", episodes_table(run, views))
            if run.kind == "dev" or run.finished_at is not None:
                body += _outcome_summary(views)
        else:
            body = head + section("Episodes", Safe(
                '<p class="sealed-note">This is a sealed evaluation. Until every episode of the band has finished, '
                'only how many have finished is shown: no outcome, exit reason, trace or video of any episode. '
                'Then all of it is released at once.</p>'))
        return html_page(f"Run {run.id}", body, principal, active="/runs",
                     crumbs=[("/cells", "cells"), (f"/cells/{run.cell_id}", run.cell_id), ("", f"run {run.id}")],
                         events=live_events([run]))


def episodes_table(run: Run, views: list[EpisodeDetail]) -> Safe:
    rows, attrs = [], []
    for e in views:
        finished = e.state in EpisodeState.FINISHED
        rows.append([
            link(f"/runs/{run.id}/episodes/{e.seed}", f"seed {e.seed}"),
            Safe(f'<span data-field="outcome">{outcome_badge(e.success, e.state)}</span>'),
            Safe(f'<span data-field="exit">{esc(e.exit_reason or "")}</span>'),
            Safe(f'<span data-field="steps">{esc(number(e.steps))}</span>'),
            Safe(f'<span data-field="sim">{esc(number(e.sim_time, 2))}</span>'),
            Safe(f'<span data-field="wall">{esc(number(e.wall_time, 2))}</span>'),
            Safe(f'<span data-field="calls">{esc(_calls_text(e.calls))}</span>'),
            Safe(f'<span data-field="media">{_media_link(run, e) if finished else ""}</span>'),
        ])
        attrs.append(f'data-run="{run.id}" data-seed="{e.seed}"')
    return table(["episode", "outcome", "exit reason", "steps", "sim s", "wall s", "calls", ""], rows,
                 cls="episodes", row_attrs=attrs, attrs=f'data-episodes="{run.id}"')


def _media_link(run: Run, e) -> Safe:
    """The episode's page: its video (admins), its frames and trace."""
    label = "&#9654; video" if e.video else "&#9654; episode"
    return Safe(f'<a href="/runs/{run.id}/episodes/{e.seed}#video">{label}</a>')


def _calls_text(calls: dict | None) -> str:
    families = (calls or {}).get("by_family") or {}
    return ", ".join(f"{k} {v}" for k, v in sorted(families.items()))


def _outcome_summary(views: list[EpisodeDetail]) -> Safe:
    reasons: dict[str, int] = {}
    for e in views:
        if e.exit_reason:
            reasons[e.exit_reason] = reasons.get(e.exit_reason, 0) + 1
    if not reasons:
        return Safe("")
    total = len(views)
    rows = [[reason, count, bar(count / total, f"{count} of {total}", "good" if reason == "success" else "")]
            for reason, count in sorted(reasons.items(), key=lambda kv: -kv[1])]
    return section("Exit reasons", table(["exit reason", "episodes", ""], rows, cls="compact"))


@router.get("/runs/{run_id}/episodes/{seed}")
@page
def episode_page(run_id: RowId, seed: Seed, request: Request):
    with signed_in(request) as (session, principal):
        row = _visible_episode(session, principal, run_id, seed)
        run = row.run
        e = visible_episode(principal, run, row)
        cell = catalog.get_cell(session, principal, run.cell_id)
        version_number = VersionNumbers(session, principal)(run.version_id)
        finished = e.state in EpisodeState.FINISHED
        facts = definition([
            ("outcome", outcome_badge(e.success, e.state)),
            ("exit reason", e.exit_reason or "-"),
            ("run", link(f"/runs/{run.id}", f"run {run.id} ({run.kind})")),
            ("cell", link(f"/cells/{cell.id}", cell.id)),
            ("version", link(f"/versions/{run.version_id}", f"v{version_number}")),
            ("steps", f"{number_text(e.steps)} of {cell.task.horizon}"),
            ("simulated time", f"{number(e.sim_time, 3)} s"),
            ("wall time", f"{number(e.wall_time, 3)} s"),
            ("attempt", e.attempt),
            ("finished", when(e.finished_at)),
        ])
        live = "" if finished else f' data-run="{run.id}" data-reload-when-seed="{e.seed}"'
        body = Safe(f'<div class="card"{live}>{facts}</div>')
        if not finished:
            body += Safe(f'<p class="note">This episode is {esc(e.state)}; the page reloads when it finishes.</p>')
        media = Safe("")
        if e.video:
            media = Safe(f'<figure class="video"><video id="episode-video" controls muted playsinline preload="auto" '
                         f'width="320" height="320" src="/runs/{run.id}/episodes/{e.seed}/video.webm"></video>'
                         f'<figcaption>scene camera, {esc(_scene_camera(e))}, '
                         f'plays at the episode\'s own pace</figcaption></figure>')
        elif finished and principal.is_admin:
            media = Safe('<p class="muted">No video was recorded for this episode.</p>')
        body += section("Video", media, anchor="video") if finished and principal.is_admin else Safe("")
        trace = e.trace or []
        if finished:
            body += section("Call trace", charts.timeline(trace, FAMILIES, e.steps or 0), anchor="trace",
                            note="One lane per budget family; a motion spans the steps it took. Click a mark for "
                                 "its row in the trace below.")
            if e.initial_state and (e.initial_state.get("frames") or e.initial_state.get("arms")):
                body += _initial_state(run, e)
            body += _frames(run, e, trace)
            body += section("Budget use", _budgets(e, cell))
            body += _timing(e)
            if e.output:
                body += section("Printed output", Safe(f'<pre class="output">{esc(e.output)}</pre>'))
            if e.error:
                body += section("Error", Safe(f'<pre class="output error">{esc(e.error)}</pre>'))
            body += section("Trace", _trace_table(run, e, trace), anchor="calls")
            if e.environment is not None:
                body += _environment(e)
        if e.infrastructure:
            body += section("Infrastructure failures", table(
                ["attempt", "at", "error"],
                [[x.get("attempt"), x.get("at"), Safe(f"<pre class='small'>{esc(x.get('error'))}</pre>")]
                 for x in e.infrastructure]))
        elif e.infra_errors:
            body += section("Infrastructure failures", Safe(
                f'<p class="muted">The worker failed {e.infra_errors} time(s) on this episode (not the program); '
                'it was retried.</p>'))
        return html_page(f"Episode: seed {e.seed} of run {run.id}", body, principal, active="/runs",
                     crumbs=[("/cells", "cells"), (f"/cells/{cell.id}", cell.id), (f"/runs/{run.id}", f"run {run.id}"),
                             ("", f"seed {e.seed}")],
                         events=live_events([run]) if not finished else None)


def number_text(v) -> str:
    return "-" if v is None else str(v)


def _scene_camera(episode) -> str:
    """The camera the worker recorded the episode's video from (it says so in the result)."""
    return str((episode.environment or {}).get("video_camera") or "?")


def _initial_state(run: Run, e) -> Safe:
    """What the harness recorded before the program started (the rig): shown where the API shows it
    (visibility.shows_initial_state: the operators, and everyone once a sealed band is released)."""
    state = e.initial_state
    frames = [(camera, f.get("frame")) for camera, f in sorted((state.get("frames") or {}).items())]
    view = initial_state_view(frames, state.get("arms") or {}, f"/runs/{run.id}/episodes/{e.seed}/frames",
                              f"seed {e.seed} initial")
    return section("Initial state", Safe(view), anchor="initial",
                   note="Recorded by the harness before the program started: every camera's frame and each arm's state.")


def _frames(run: Run, e, trace: list[dict]) -> Safe:
    captures = [entry for entry in trace if entry.get("call") == "capture"]
    if not captures:
        return section("Captured frames", Safe('<p class="muted">The program captured no frame.</p>'))
    cells = []
    for entry in captures:
        caption = esc(f"#{entry.get('i')} {(entry.get('args') or {}).get('cam', '')} · t={entry.get('t_sim')} s")
        if entry.get("frame"):
            src = esc(f"/runs/{run.id}/episodes/{e.seed}/frames/{entry['frame']}{FRAME_SUFFIX}")
            cells.append(f'<figure><a href="{src}"><img src="{src}" width="160" height="160" loading="lazy" '
                         f'alt="capture {esc(entry.get("i"))}"></a><figcaption>{caption}</figcaption></figure>')
        else:
            cells.append(f'<figure class="missing"><div>not stored</div><figcaption>{caption}</figcaption></figure>')
    return section("Captured frames", Safe(f'<div class="gallery">{"".join(cells)}</div>'),
                   note="What the program saw: each api.capture() as it was returned (RGB).")


def _budgets(e, cell) -> Safe:
    calls = e.calls or {}
    used, limits = calls.get("by_family") or {}, calls.get("limits") or {}
    rows = []
    for family in sorted(set(used) | set(limits)):
        n, limit = used.get(family, 0), limits.get(family)
        fraction = n / limit if limit else 0.0
        rows.append([family, n, limit if limit is not None else "-",
                     bar(fraction, f"{n} of {limit}", "bad" if limit and n >= limit else "")])
    wall_budget = (cell.budgets or {}).get("wall_seconds")
    if wall_budget and e.wall_time is not None:
        rows.append(["wall clock (s)", number(e.wall_time, 2), wall_budget, bar(e.wall_time / wall_budget)])
    if e.steps is not None:
        rows.append(["control steps", e.steps, cell.task.horizon, bar(e.steps / cell.task.horizon)])
    by_call = calls.get("by_call") or {}
    detail = ", ".join(f"{k} {v}" for k, v in sorted(by_call.items()))
    return table(["budget", "used", "limit", ""], rows, cls="compact") + (
        Safe(f'<p class="note">calls: {esc(detail)}</p>') if detail else "")


def _timing(e) -> Safe:
    timing = e.timing or {}
    total = sum(v for v in timing.values() if isinstance(v, (int, float))) or 0.0
    if not total:
        return Safe("")
    segments, keys = [], []
    for i, (name, seconds) in enumerate(timing.items()):
        width = 100 * seconds / total
        segments.append(f'<span style="width:{width:.2f}%;background:{charts.colour(i)}" '
                        f'title="{esc(name)}: {seconds:.3f} s"></span>')
        keys.append(f'<span class="key"><i style="background:{charts.colour(i)}"></i>{esc(name)} {seconds:.3f} s</span>')
    return section("Where the wall time went", Safe(f'<div class="stack">{"".join(segments)}</div>'
                                                    f'<div class="legend">{"".join(keys)}</div>'))


def _short_json(value, limit: int = 160) -> Safe:
    text = json.dumps(value, separators=(",", ":"), default=str)
    if len(text) <= limit:
        return Safe(f"<code>{esc(text)}</code>")
    return Safe(f"<details><summary><code>{esc(text[:limit])}…</code></summary>"
                f"<pre class='small'>{esc(json.dumps(value, indent=1, default=str))}</pre></details>")


def _trace_table(run: Run, e, trace: list[dict]) -> Safe:
    rows, attrs = [], []
    for entry in trace:
        if "error" in entry:
            outcome = Safe(f'<span class="bad-text">error: {esc(entry["error"])}</span>')
        elif "ended" in entry:
            outcome = Safe(f'<span class="bad-text">episode ended: {esc(entry["ended"])}</span>')
        else:
            outcome = _short_json(entry.get("result"))
        frame = ""
        if entry.get("frame"):
            frame = link(f"/runs/{run.id}/episodes/{e.seed}/frames/{entry['frame']}{FRAME_SUFFIX}", "frame")
        rows.append([entry.get("i"), entry.get("step"), entry.get("t_sim"),
                     Safe(f'<span class="call {esc(FAMILIES.get(entry.get("call"), "other"))}">{esc(entry.get("call"))}</span>'),
                     _short_json(entry.get("args"), 100), outcome, number(entry.get("ms"), 2), frame])
        attrs.append(f'id="call-{esc(entry.get("i"))}"')
    return table(["#", "step", "t (s)", "call", "args", "result", "ms", ""], rows, cls="trace", row_attrs=attrs)


def _environment(e) -> Safe:
    environment = e.environment or {}
    versions = environment.get("versions") or {}
    jail = environment.get("jail") or []
    items = [(name, version) for name, version in sorted(versions.items())]
    items.append(("jail", " + ".join(jail) or "-"))
    return section("Environment", definition(items))


# --- media -----------------------------------------------------------------------------------------
@router.get("/runs/{run_id}/episodes/{seed}/video.webm")
@page
def episode_video(run_id: RowId, seed: Seed, request: Request):
    with signed_in(request) as (session, principal):
        e = _visible_episode(session, principal, run_id, seed)
        if not principal.is_admin:  # a scene camera sees what the program did not: for admins only
            raise NotFound(f"episode {seed} of run {run_id} has no video")
        path = blob_store(request).path(VIDEOS, e.video or "", VIDEO_SUFFIX)
        if not e.video or not path.exists():
            raise NotFound(f"episode {seed} of run {run_id} has no video")
    return FileResponse(path, media_type=VIDEO_MEDIA_TYPE, headers={"Cache-Control": MEDIA_CACHE})


@router.get("/runs/{run_id}/episodes/{seed}/frames/{name}")
@page
def episode_frame(run_id: RowId, seed: Seed, name: str, request: Request):
    with signed_in(request) as (session, principal):
        e = _visible_episode(session, principal, run_id, seed)
        sha = name.removesuffix(FRAME_SUFFIX)
        if not visible_frame(principal, e.run, e, sha):
            raise NotFound(f"episode {seed} of run {run_id} has no frame {sha[:16]}")
        path = blob_store(request).path(FRAMES, sha, FRAME_SUFFIX)
        if not path.exists():
            raise NotFound(f"frame {sha[:16]} is not stored")
    return FileResponse(path, media_type="image/jpeg", headers={"Cache-Control": MEDIA_CACHE})


# --- live progress ---------------------------------------------------------------------------------
def _snapshot(request: Request, run_ids: list[int]) -> list[dict]:
    """Each run as the API's GET /runs/{id} gives it to this caller, right now."""
    with request.app.state.sessions() as session:
        principal = principal_of(request, session)
        if principal is None:
            raise SignInRequired()
        return [visible_run(principal, runs.get_run(session, principal, run_id)).model_dump(mode="json")
                for run_id in run_ids]


def _cell_runs(request: Request, cell_id: str) -> list[int]:
    with request.app.state.sessions() as session:
        principal = principal_of(request, session)
        if principal is None:
            raise SignInRequired()
        catalog.get_cell(session, principal, cell_id)
        return [r.id for r in runs.list_runs(session, principal, cell_id, 50) if r.finished_at is None]


def _event(name: str, data: dict, ident: str | None = None) -> str:
    head = f"id: {ident}\n" if ident else ""
    return f"{head}event: {name}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"


def _stream(request: Request, find_runs):
    """Every run `find_runs()` names, its state at once; then, for a browser (Accept: text/event-stream),
    each change as it happens until every run has finished (then `end`) or the stream's time is up (the
    browser reconnects). Anyone else gets the first snapshot and the end of the stream."""
    try:
        run_ids = find_runs()
        first = _snapshot(request, run_ids)
    except SignInRequired:
        return PlainTextResponse("sign in first", status_code=401)
    except DomainError as exc:
        return PlainTextResponse(exc.message, status_code=exc.status_code)
    live = "text/event-stream" in request.headers.get("accept", "")
    state = request.app.state
    poll = getattr(state, "events_poll_seconds", EVENTS_POLL_SECONDS)
    lifetime = getattr(state, "events_max_seconds", EVENTS_MAX_SECONDS)

    async def events():
        yield "retry: 2000\n\n"
        last: dict[int, str] = {}
        snapshot = first
        started = last_sent = time.monotonic()
        while True:
            for run in snapshot:
                text = json.dumps(run, sort_keys=True)
                if last.get(run["id"]) != text:
                    last[run["id"]] = text
                    last_sent = time.monotonic()
                    yield _event("run", run, f"{run['id']}-{run['finished']}")
            if all(run["state"] == "done" for run in snapshot) or not live:
                yield _event("end", {"runs": [run["id"] for run in snapshot]})
                return
            if time.monotonic() - started > lifetime or await request.is_disconnected():
                return
            if time.monotonic() - last_sent > EVENTS_KEEPALIVE_SECONDS:
                last_sent = time.monotonic()
                yield ": keepalive\n\n"
            await asyncio.sleep(poll)
            try:
                snapshot = await run_in_threadpool(_snapshot, request, run_ids)
            except (SignInRequired, DomainError):  # the key was revoked, or the run is gone
                yield _event("end", {"runs": []})
                return

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})


@router.get("/events/runs/{run_id}")
def run_events(run_id: RowId, request: Request):
    """A run's progress as server-sent events (`run` events holding what GET /api/v1/runs/{id} holds)."""
    return _stream(request, lambda: [run_id])


@router.get("/events/cells/{cell_id}")
def cell_events(cell_id: str, request: Request):
    """The cell's unfinished runs (as of connecting), each change as a `run` event."""
    return _stream(request, lambda: _cell_runs(request, cell_id))
