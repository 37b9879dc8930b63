"""Pieces several pages share: a run's progress as the API reports it (server/runs/visibility.py: sealed
runs show only how many episodes finished, development success only to whom it may be shown), run
tables, the cells table, version numbers, the blob store."""

from __future__ import annotations

from fastapi import Request
from sqlalchemy.orm import Session

from core.blobs import BlobStore
from core.models.runs import Run
from server.auth.service import Principal
from server.errors import NotFound
from server.leaderboard import service as leaderboard
from server.programs import service as programs
from server.runs.schemas import RunOut
from server.runs.visibility import visible_run
from web.html import Safe, badge, bar, esc, link, table, when

STATE_KINDS = {"done": "good", "running": "running", "queued": "idle"}
SEALED_STATES = {"released": "good", "running": "sealed", "frozen": "running", "not frozen": "idle"}


def blob_store(request: Request) -> BlobStore:
    return BlobStore(request.app.state.settings.data_dir)


class VersionNumbers:
    """Version id -> its number in its cell, looked up through the programs service (scope included)."""

    def __init__(self, session: Session, principal: Principal):
        self.session, self.principal, self._known = session, principal, {}

    def __call__(self, version_id: int) -> int | None:
        if version_id not in self._known:
            try:
                self._known[version_id] = programs.get_version(self.session, self.principal, version_id).number
            except NotFound:
                self._known[version_id] = None
        return self._known[version_id]


MAX_STREAMS = 4  # a browser holds ~6 connections per host; leave room for the page's images


def live_events(runs: list[Run]) -> list[str]:
    """Event streams for the unfinished runs a page shows."""
    return [f"/events/runs/{r.id}" for r in runs if r.finished_at is None][:MAX_STREAMS]


def progress(out: RunOut, *, live: bool = True) -> Safe:
    """State, finished/total and a meter, each a field the page's script updates from the run's events."""
    fraction = out.finished / out.total if out.total else 0.0
    parts = [
        f'<span data-field="state">{badge(out.state, STATE_KINDS.get(out.state, ""))}</span>',
        f'<span class="count"><span data-field="progress">{out.finished}/{out.total}</span> finished</span>',
        f'<span data-field="meter">{bar(fraction, f"{out.finished} of {out.total}")}</span>',
    ]
    if out.successes is not None:
        parts.append(f'<span class="count"><span data-field="successes">{out.successes}</span> successes</span>')
    elif out.kind == "sealed":
        parts.append('<span class="count muted" data-field="successes">outcomes sealed</span>')
    return Safe(f'<span class="progress">{"".join(parts)}</span>')


def run_attrs(run: Run, *, reload_when_done: bool = False) -> str:
    attrs = f'data-run="{run.id}" data-kind="{esc(run.kind)}"'
    if reload_when_done:
        attrs += ' data-reload-when-done="1"'
    return attrs


def runs_table(runs: list[Run], numbers: VersionNumbers, *, show_cell: bool = True) -> Safe:
    rows, attrs = [], []
    for run in runs:
        out = visible_run(numbers.principal, run)
        number = numbers(run.version_id)
        row = [link(f"/runs/{run.id}", f"run {run.id}"),
               badge("sealed", "sealed") if run.kind == "sealed" else badge("dev", "dev")]
        if show_cell:
            row.append(link(f"/cells/{run.cell_id}", run.cell_id))
        row += [link(f"/versions/{run.version_id}", f"v{number}") if number else "-",
                seeds_text(run.seeds), progress(out), when(run.created_at)]
        rows.append(row)
        attrs.append(run_attrs(run, reload_when_done=run.kind == "sealed"))
    headers = ["run", "kind"] + (["cell"] if show_cell else []) + ["version", "seeds", "progress", "created"]
    return table(headers, rows, cls="runs", row_attrs=attrs)


def seeds_text(seeds: list[int]) -> str:
    """[51, 52, 53, 60] -> '51-53, 60'."""
    parts, start, previous = [], None, None
    for s in sorted(seeds):
        if start is None:
            start = previous = s
        elif s == previous + 1:
            previous = s
        else:
            parts.append(f"{start}-{previous}" if previous != start else str(start))
            start = previous = s
    if start is not None:
        parts.append(f"{start}-{previous}" if previous != start else str(start))
    return ", ".join(parts)


def cells_table(session, principal, cells) -> Safe:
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
