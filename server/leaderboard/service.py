"""The leaderboard: released sealed results per cell, tables by suite x axis x arm (macro-averaged
over cells, as the paper's Tables 2 and 3), paired per-cell comparisons between arms, and development
efficiency (the paper's Fig. 4 and Appendix B). Only released (complete) sealed bands count."""

from __future__ import annotations

import itertools
import statistics
from collections import defaultdict
from dataclasses import asdict, dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session, load_only

from core.models.agents import AgentSession
from server.auth.service import Principal, scoped
from server.catalog.service import list_cells
from core.models.catalog import Cell
from core.models.programs import ProgramVersion
from core.models.runs import Run
from server.runs.service import summarized_episodes
from server.runs.visibility import released as sealed_released, shows_dev_success


@dataclass
class CellResult:
    cell: str
    suite: str
    task: str
    axis: str
    arm: str
    frozen_version: int | None
    sealed_state: str  # not frozen | frozen | running | released
    successes: int | None
    episodes: int | None
    success_rate: float | None
    infrastructure_failures: int | None
    versions: int
    dev_episodes: int
    first_dev_success_version: int | None  # the version number (1-based) of the first dev success
    dev_success_by_version: dict[int, list[int]]  # version number -> [successes, episodes]
    dev_success_shown: bool = True  # False: the caller may not see this cell's development success
    agent_hours: float | None = None
    output_tokens: int | None = None
    judged_by: str = "predicate"  # or "human": a person judged each sealed trial (the rig)


def cell_results(session: Session, principal: Principal) -> list[CellResult]:
    """Each visible cell's row; development success only where the caller may see it."""
    cells = list_cells(session, principal)
    facts = _CellFacts.read(session, principal)
    return [_result(cell, facts) if shows_dev_success(principal, cell) else _hide_dev_success(_result(cell, facts))
            for cell in cells]


@dataclass
class _CellFacts:
    """What the rows are made of, for all the caller's cells in four queries, whatever their number (a
    query or three a cell took 0.8 s of CPU for the built-in catalog's 490 cells): their runs with their
    episodes' outcomes (not their traces), version numbers and agent sessions' totals (not transcripts)."""

    runs: dict[str, list[Run]]
    numbers: dict[str, dict[int, int]]  # cell -> version id -> version number
    agents: dict[str, list[AgentSession]]

    @classmethod
    def read(cls, session: Session, principal: Principal) -> "_CellFacts":
        runs, numbers, agents = defaultdict(list), defaultdict(dict), defaultdict(list)
        runs_in_scope = scoped(select(Run), Run.cell_id, principal).options(summarized_episodes()).order_by(Run.id)
        for run in session.scalars(runs_in_scope):
            runs[run.cell_id].append(run)
        versions = select(ProgramVersion.cell_id, ProgramVersion.id, ProgramVersion.number)
        for cell_id, version_id, number in session.execute(scoped(versions, ProgramVersion.cell_id, principal)):
            numbers[cell_id][version_id] = number
        totals = load_only(AgentSession.cell_id, AgentSession.output_tokens, AgentSession.started_at,
                           AgentSession.finished_at)
        for agent in session.scalars(scoped(select(AgentSession), AgentSession.cell_id, principal).options(totals)):
            agents[agent.cell_id].append(agent)
        return cls(runs, numbers, agents)


def _hide_dev_success(result: CellResult) -> CellResult:
    result.dev_success_shown, result.first_dev_success_version = False, None
    result.dev_success_by_version = {}
    return result


def _result(cell: Cell, facts: _CellFacts) -> CellResult:
    runs, numbers, agents = facts.runs[cell.id], facts.numbers[cell.id], facts.agents[cell.id]
    sealed = next((r for r in runs if r.kind == "sealed"), None)
    by_version = {numbers[version_id]: tally for version_id, tally in _dev_tallies(runs).items()}
    released = sealed is not None and sealed_released(sealed)
    scored = [e for e in sealed.episodes if e.state == "done"] if released else []
    return CellResult(
        cell=cell.id, suite=cell.task.suite_id, task=cell.task_id, axis=cell.axis, arm=cell.arm,
        frozen_version=numbers.get(cell.frozen_version_id),
        sealed_state="released" if released else "running" if sealed else "frozen" if cell.frozen_version_id
        else "not frozen",
        successes=sum(bool(e.success) for e in scored) if released else None,
        episodes=len(sealed.episodes) if released else None,
        success_rate=round(sum(bool(e.success) for e in scored) / len(sealed.episodes), 4) if released else None,
        infrastructure_failures=sum(e.state == "failed" for e in sealed.episodes) if released else None,
        versions=len(numbers), dev_episodes=sum(t[1] for t in by_version.values()),
        first_dev_success_version=min((v for v, t in by_version.items() if t[0]), default=None),
        dev_success_by_version=dict(sorted(by_version.items())),
        agent_hours=round(sum(a.hours or 0 for a in agents), 4) if agents else None,
        output_tokens=sum(a.output_tokens for a in agents) if agents else None,
        judged_by=cell.task.judge,
    )


def _dev_tallies(runs: list[Run]) -> dict[int, list[int]]:
    """Version id -> [successes, episodes] over the finished development episodes of these runs."""
    tallies: dict[int, list[int]] = defaultdict(lambda: [0, 0])
    for run in (r for r in runs if r.kind == "dev"):
        for episode in run.episodes:
            if episode.state == "done":
                tallies[run.version_id][0] += bool(episode.success)
                tallies[run.version_id][1] += 1
    return dict(tallies)


def version_development(principal: Principal, cell: Cell, runs: list[Run]) -> dict[int, tuple[int | None, int]]:
    """Version id -> (development successes, finished development episodes) of a cell's versions, the
    successes None where this caller may not see them (server/runs/visibility.py)."""
    shown = shows_dev_success(principal, cell)
    return {version_id: (successes if shown else None, episodes)
            for version_id, (successes, episodes) in _dev_tallies(runs).items()}


def table(results: list[CellResult]) -> list[dict]:
    """Success macro-averaged over the released cells of each suite x axis x arm."""
    groups = defaultdict(list)
    for r in results:
        if r.success_rate is not None:
            groups[(r.suite, r.axis, r.arm)].append(r)
    return [{"suite": suite, "axis": axis, "arm": arm, "cells": len(rows),
             "macro_success": round(statistics.mean(r.success_rate for r in rows), 4),
             "successes": sum(r.successes for r in rows), "episodes": sum(r.episodes for r in rows)}
            for (suite, axis, arm), rows in sorted(groups.items())]


def paired(results: list[CellResult]) -> list[dict]:
    """For each pair of arms: over the (task, axis) cells both have released, wins, losses and ties."""
    released = {(r.task, r.axis, r.arm): r for r in results if r.success_rate is not None}
    arms = sorted({arm for _, _, arm in released})
    comparisons = []
    for a, b in itertools.combinations(arms, 2):
        pairs = [(released[(t, x, a)], released[(t, x, b)]) for t, x, arm in released
                 if arm == a and (t, x, b) in released]
        if not pairs:
            continue
        comparisons.append({
            "arm": a, "versus": b, "cells": len(pairs),
            "wins": sum(p.successes > q.successes for p, q in pairs),
            "losses": sum(p.successes < q.successes for p, q in pairs),
            "ties": sum(p.successes == q.successes for p, q in pairs),
            "episodes": [sum(p.successes for p, _ in pairs), sum(q.successes for _, q in pairs),
                         sum(p.episodes for p, _ in pairs)],
        })
    return comparisons


def development(results: list[CellResult]) -> list[dict]:
    """Development cost per arm: medians over cells, as in the paper's Appendix B."""
    groups = defaultdict(list)
    for r in results:
        if r.versions:
            groups[r.arm].append(r)
    summary = []
    for arm, rows in sorted(groups.items()):
        shown = all(r.dev_success_shown for r in rows)
        firsts = [r.first_dev_success_version for r in rows if r.first_dev_success_version is not None]
        summary.append({
            "arm": arm, "cells": len(rows),
            "median_versions": statistics.median(r.versions for r in rows),
            "median_dev_episodes": statistics.median(r.dev_episodes for r in rows),
            "cells_with_a_dev_success": len(firsts) if shown else None,
            "median_first_success_version": statistics.median(firsts) if firsts and shown else None,
            "median_agent_hours": _median([r.agent_hours for r in rows]),
            "median_output_tokens": _median([r.output_tokens for r in rows]),
        })
    return summary


def development_curves(results: list[CellResult]) -> dict[str, list[tuple[int, float]]]:
    """Per arm, the mean development success of each cell's current program at version k (the paper's
    Fig. 4a): a version without development episodes keeps its predecessor's rate, a cell past its last
    version keeps its final one, and a cell none of whose versions up to k was run yet does not count."""
    by_arm = defaultdict(list)
    for r in results:
        tallies = {k: v for k, v in r.dev_success_by_version.items() if v[1]}
        if tallies:
            by_arm[r.arm].append(tallies)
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


def _median(values):
    present = [v for v in values if v is not None]
    return statistics.median(present) if present else None


def leaderboard(session: Session, principal: Principal) -> dict:
    results = cell_results(session, principal)
    return {"cells": [asdict(r) for r in results], "table": table(results), "paired": paired(results),
            "development": development(results), "curves": development_curves(results)}


CSV_COLUMNS = ["cell", "suite", "task", "axis", "arm", "sealed_state", "frozen_version", "successes", "episodes",
               "success_rate", "infrastructure_failures", "versions", "dev_episodes", "first_dev_success_version",
               "agent_hours", "output_tokens", "judged_by"]


def csv_text(session: Session, principal: Principal) -> str:
    import csv
    import io

    out = io.StringIO()
    writer = csv.DictWriter(out, CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for result in cell_results(session, principal):
        writer.writerow(asdict(result))
    return out.getvalue()
