"""A program version's page: its facts, static-check verdict, provenance, diff from the previous
version, source and runs."""

from __future__ import annotations

import json

from fastapi import APIRouter, Request

from server.catalog import service as catalog
from server.params import RowId
from server.programs import service as programs
from server.runs import service as runs
from web.access import page, signed_in
from web.cell_pages import dev_form
from web.common import VersionNumbers, live_events, runs_table
from web.highlight import code_block, diff_block
from web.html import Safe, badge, definition, esc, link, page as html_page, section, table, when

router = APIRouter(include_in_schema=False)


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
            body += section("Run it", dev_form(cell, siblings, chosen=version.id))
        body += section("Source", code_block(version.source), anchor="source")
        mine = [r for r in runs.list_runs(session, principal, cell.id, 200) if r.version_id == version.id]
        body += section("Runs of this version", runs_table(mine, VersionNumbers(session, principal), show_cell=False))
        return html_page(f"{cell.id} v{version.number}", body, principal, active="/cells",
                         crumbs=[("/cells", "cells"), (f"/cells/{cell.id}", cell.id), ("", f"v{version.number}")],
                         events=live_events(mine))
