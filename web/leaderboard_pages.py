"""The leaderboard: sealed success by suite, axis and arm (the paper's Tables 2-3 and Fig. 3), paired
comparisons, development efficiency (Fig. 4a) and cost, and every cell's row."""

from __future__ import annotations

from fastapi import APIRouter, Request

from server.leaderboard import service as leaderboard
from web import charts
from web.access import page, signed_in
from web.common import SEALED_STATES
from web.html import Safe, badge, link, page as html_page, percent, section, table

router = APIRouter(include_in_schema=False)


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
    curves = board["curves"]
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
        [[link(f"/cells/{c['cell']}", c["cell"]) + (badge("human-judged") if c.get("judged_by") == "human" else ""),
          badge(c["sealed_state"], SEALED_STATES.get(c["sealed_state"], "")),
          f'{c["successes"]}/{c["episodes"]} ({percent(c["success_rate"])})' if c["success_rate"] is not None else "-",
          c["versions"], c["dev_episodes"],
          f'v{c["first_dev_success_version"]}' if c["first_dev_success_version"] else "-"] for c in shown]),
        note="Cells with a version or a freeze. CSV: /api/v1/leaderboard.csv")
    return html_page("Leaderboard", body, principal, active="/leaderboard")
