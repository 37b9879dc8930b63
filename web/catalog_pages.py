"""Suites, tasks with their start frames per axis, and the list of cells."""

from __future__ import annotations

from collections import defaultdict

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, Response

from core.database import transaction
from core.models.jobs import JobState
from server.catalog import service as catalog
from server.errors import NotFound
from server.jobs import service as job_service
from web import startframes
from web.access import page, signed_in
from web.common import cells_table
from web.html import Safe, definition, esc, link, page as html_page, section, table

router = APIRouter(include_in_schema=False)


def _start_frame_img(request: Request, task_id: str, axis: str, spec: startframes.FrameSpec, size: int = 160) -> Safe:
    """The frame, or a placeholder that the page's script swaps for it once a worker has rendered it."""
    src = f"/tasks/{task_id}/axes/{axis}/start.png"
    pending = "" if startframes.cached(request.app.state.settings.data_dir, task_id, axis, spec) else " data-pending"
    return Safe(f'<figure class="start"><a href="{esc(src)}"><img src="{esc(src)}"{pending} width="{size}" height="{size}" '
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
                frames = Safe('<div class="frames">' + "".join(_start_frame_img(request, task.id, a, spec) for a, spec in axes.items()) + "</div>") \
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
                figures.append(Safe(f'<div class="axis">{_start_frame_img(request, task.id, axis, spec, 256)}'
                                    f'<p>{esc(" / ".join(intents))}</p><p class="note">seed {spec.seed}'
                                    f'{esc(", layout " + spec.scene["layout"]) if spec.scene.get("layout") else ""}'
                                    f'{esc(", rewarded " + spec.env_name) if spec.env_name != task.env_name and principal.is_admin else ""}'
                                    f'</p></div>'))
            body += section("Start frame per axis", Safe('<div class="axes">' + "".join(figures) + "</div>"))
        body += section("Cells", cells_table(session, principal, cells))
        body += section("Notes", Safe(f'<pre class="output">{esc(task.notes)}</pre>'))
        return html_page(task.id, body, principal, active="/suites",
                         crumbs=[("/suites", "suites"), ("", task.id)])


@router.get("/tasks/{task_id}/axes/{axis}/start.png")
@page
def start_frame(task_id: str, axis: str, request: Request):
    """The cached PNG; else a placeholder (202) while a worker renders the task's frames, or why it could not."""
    data_dir = request.app.state.settings.data_dir
    with signed_in(request) as (session, principal):
        task = catalog.get_task(session, task_id, principal)
        specs = startframes.axes(task, catalog.list_cells(session, principal))
        if axis not in specs:
            raise NotFound(f"task {task_id!r} has no axis {axis!r}")
    path = startframes.cached(data_dir, task_id, axis, specs[axis])
    if path is not None:
        return FileResponse(path, media_type="image/png", headers={"Cache-Control": "private, max-age=86400"})
    with transaction(request.app.state.sessions) as session:  # committed before the response
        job = job_service.request_start_frames(session, task_id, specs[axis].backend,
                                               startframes.missing(data_dir, task_id, specs))
        failed, error = job.state == JobState.FAILED, job.error
    if failed:
        return Response(f"the start frames of {task_id} could not be rendered: {(error or '')[-500:]}",
                        status_code=503, media_type="text/plain")
    return Response(startframes.PLACEHOLDER, status_code=202, media_type="image/svg+xml",
                    headers={"Cache-Control": "no-store", "Retry-After": "5"})


@router.get("/cells")
@page
def cells_page(request: Request):
    with signed_in(request) as (session, principal):
        cells = catalog.list_cells(session, principal)
        return html_page("Cells", cells_table(session, principal, cells), principal, active="/cells")
