"""A pack's page: keyframes with every view, the gripper-event table, trajectory plots, frame strips
around each event, its arrays and its action stream."""

from __future__ import annotations

import json

from fastapi import APIRouter, Request

from server.errors import NotFound
from server.packs import service as packs
from web import charts
from web.access import page, signed_in
from web.common import blob_store
from web.html import Safe, badge, definition, esc, link, page as html_page, section, short, table

router = APIRouter(include_in_schema=False)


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
    blobs = blob_store(request)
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
    if actions.get("omitted"):
        body += section("Action stream", definition([("left out", actions["omitted"])]))
    elif actions:
        body += section("Action stream", definition([
            ("file", link(files + actions.get("file", "actions.npy"), actions.get("file", "actions.npy"))),
            ("shape", " x ".join(map(str, actions.get("shape", [])))), ("meaning", actions.get("meaning", "")),
            ("components", ", ".join(actions.get("components") or []))]))
    return html_page(f"Pack {position} of {cell_id}", body, principal, active="/cells",
                     crumbs=[("/cells", "cells"), (f"/cells/{cell_id}", cell_id), ("", f"pack {short(pack.sha256)}")])
