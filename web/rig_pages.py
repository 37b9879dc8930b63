"""The operator's and the judge's page of a human-judged sealed band (the rig): the next trial to arrange,
a button to confirm its scene, each trial's state, and the judge's form for a trial that has run. Rules
come from server/trials/service.py; verdicts appear once the whole band is judged."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Form, Request
from fastapi.responses import FileResponse, RedirectResponse

from core.blobs import FRAME_SUFFIX, MEDIA_CACHE
from server.trials import service as trials
from server.trials.endpoints import Number
from server.trials.schemas import band_out
from web.access import acting, page, signed_in
from web.common import blob_store
from web.html import Safe, badge, definition, esc, form, link, outcome_badge, page as html_page, section, table, when

router = APIRouter()


@router.get("/cells/{cell_id}/trials")
@page
def band_page(cell_id: str, request: Request):
    with signed_in(request) as (session, principal):
        found = trials.band(session, principal, cell_id)
        out = band_out(found, principal)
        is_judge = principal.role == "judge"
        barred = is_judge and trials.developed_by(session, found.cell, principal.key_id)
        body = definition([("cell", link(f"/cells/{cell_id}", cell_id)), ("sealed run", link(f"/runs/{out.run}",
                           f"run {out.run}")), ("trials", f"{out.judged} of {out.size} judged"),
                           ("released", "yes" if out.released else "no: verdicts are shown once every trial is judged")])
        body += section("Next trial", _next(cell_id, out), anchor="next")
        if barred:
            body += Safe('<p class="bad">This key developed or froze the cell: it may not judge it.</p>')
        rows = [[t.number, badge(t.state, "good" if t.state == "judged" else ""), t.episode_state, when(t.confirmed_at),
                 when(t.judged_at), outcome_badge(t.success, "done") if out.released else "sealed",
                 esc(t.note or "") if out.released else "",
                 _judge_form(cell_id, t) if is_judge and not barred and _runs_done(t) else ""]
                for t in out.trials]
        body += section("Trials", table(["trial", "state", "episode", "confirmed", "judged", "verdict", "note", ""], rows))
        recorded = [t for t in reversed(out.trials) if t.initial_state is not None]
        if recorded:
            body += section("Initial states", Safe("".join(_initial_state(cell_id, t) for t in recorded)),
                            anchor="initial", note="What the harness recorded before each program started: every "
                                                   "camera's frame and both arms' state (latest trial first).")
        return html_page(f"Trials of {cell_id}", body, principal, crumbs=[("/cells", "cells"),
                                                                        (f"/cells/{cell_id}", cell_id)])


def _next(cell_id: str, out) -> Safe:
    if out.under_way is not None:
        trial = next(t for t in out.trials if t.number == out.under_way)
        if _runs_done(trial):
            return Safe(f"<p>Trial {trial.number} has run: the judge marks it, then the next scene is arranged.</p>")
        return Safe(f"<p>Trial {trial.number} is under way ({esc(trial.episode_state)}): it runs on the rig, then "
                    "the judge marks it.</p>")
    if out.next is None:
        return Safe("<p>Every trial has run.</p>")
    return Safe(f"<p>Arrange the scene for trial {out.next} (vary the initial state), then confirm. The harness "
                "records every camera's frame and both arms' state before the program starts.</p>") + \
        form(f"/cells/{cell_id}/trials/{out.next}/confirm", "", f"Scene arranged: run trial {out.next}",
             confirm=f"Is the scene of trial {out.next} arranged and the rig clear of people?")


def _initial_state(cell_id: str, trial) -> str:
    frames = [(f.camera, f.frame) for f in trial.initial_state.frames]
    return (f'<h3 id="initial-{trial.number}">Trial {trial.number}</h3>'
            + initial_state_view(frames, trial.initial_state.arms, f"/cells/{cell_id}/trials/{trial.number}/frames",
                                 f"trial {trial.number}"))


def initial_state_view(frames: list[tuple[str, str | None]], arms: dict, frames_url: str, alt: str) -> str:
    """A recorded initial state: each camera's frame (camera, sha256 or None where it was not stored), served
    under `frames_url`, and each arm's joints, tool pose and jaw."""
    cells = []
    for camera, sha in frames:
        caption = esc(camera)
        if sha:
            src = esc(f"{frames_url}/{sha}{FRAME_SUFFIX}")
            cells.append(f'<figure><a href="{src}"><img src="{src}" width="160" height="160" loading="lazy" '
                         f'alt="{esc(alt)} {caption}"></a><figcaption>{caption}</figcaption></figure>')
        else:
            cells.append(f'<figure class="missing"><div>not stored</div><figcaption>{caption}</figcaption></figure>')
    rows = [[esc(arm), _numbers(s.get("joints")), _numbers(s.get("eef_pos")), _numbers(s.get("eef_rotvec")),
             _numbers([s["jaw_width"]]) if s.get("jaw_width") is not None else ""]
            for arm, s in sorted(arms.items())]
    return (f'<div class="gallery">{"".join(cells)}</div>'
            + str(table(["arm", "joints (rad)", "tool position (m)", "tool rotation (rotvec)", "jaw width (m)"], rows)))


def _numbers(values) -> str:
    return esc(", ".join(f"{float(v):.4f}" for v in values or []))


def _runs_done(trial) -> bool:
    return trial.state == "confirmed" and trial.episode_state in ("done", "failed")


def _judge_form(cell_id: str, trial) -> Safe:
    fields = Safe('<select name="success" required><option value="">verdict...</option>'
                  '<option value="true">success</option><option value="false">failure</option></select> '
                  '<input type="text" name="note" maxlength="2000" placeholder="note (optional)">')
    return form(f"/cells/{cell_id}/trials/{trial.number}/judgment", fields, "judge", cls="inline")


@router.post("/cells/{cell_id}/trials/{number}/confirm")
@page
def confirm_trial(cell_id: str, number: Number, request: Request):
    with acting(request) as (session, principal):
        trials.confirm(session, principal, cell_id, number)
    return RedirectResponse(f"/cells/{cell_id}/trials", status_code=303)


@router.post("/cells/{cell_id}/trials/{number}/judgment")
@page
def judge_trial(cell_id: str, number: Number, request: Request, success: Annotated[bool, Form()],
                note: Annotated[str, Form(max_length=trials.MAX_NOTE_CHARS)] = ""):
    with acting(request) as (session, principal):
        trials.judge(session, principal, cell_id, number, success, note.strip() or None)
    return RedirectResponse(f"/cells/{cell_id}/trials", status_code=303)


@router.get("/cells/{cell_id}/trials/{number}/frames/{name}")
@page
def initial_frame(cell_id: str, number: Number, name: str, request: Request):
    with signed_in(request) as (session, principal):
        path = trials.initial_frame(session, principal, blob_store(request), cell_id, number,
                                    name.removesuffix(FRAME_SUFFIX))
    return FileResponse(path, media_type="image/jpeg", headers={"Cache-Control": MEDIA_CACHE})
