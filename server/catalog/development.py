"""Bounded development, the one place for its rule: each cell's agents get a fixed number of development
episodes and program versions (the paper's bounded development band; a budget of 0 episodes is its
"verification loop removed" ablation), and at most QUEUE_CAP of a cell's development episodes wait in the
queue at once, so that no agent fills the workers (the queue serves cells round-robin: runs/queue.py).

Submitting a version and queueing a development run reserve what they use first, with the cell's row
locked (`lock`), so concurrent requests cannot overshoot: nothing is stored that the budget does not
cover. The budgets apply to every key, admins included; an admin sets them per cell (`configure`).
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import case, func, select, update
from sqlalchemy.orm import Session

from core.models.catalog import Cell
from server.errors import Conflict, NotFound, TooMany
from core.models.programs import ProgramVersion
from core.models.runs import Episode, EpisodeState, Run

QUEUE_CAP = 30  # development episodes of one cell waiting (queued, not yet started) at once
MAX_BUDGET = 100_000


@dataclass(frozen=True)
class Allowance:
    budget: int
    used: int

    @property
    def left(self) -> int:
        return max(self.budget - self.used, 0)


@dataclass(frozen=True)
class Development:
    """What a cell's development may still use."""

    episodes: Allowance
    versions: Allowance
    queued: int
    queue_cap: int
    feedback: bool


def development(session: Session, cell: Cell) -> Development:
    return developments(session, [cell])[cell.id]


MAX_NAMED_CELLS = 500  # a longer list of cells is counted over every cell (one IN list stays short)


def developments(session: Session, cells: list[Cell]) -> dict[str, Development]:
    """Each cell's development state, in two queries however many cells."""
    named = [cell.id for cell in cells] if len(cells) <= MAX_NAMED_CELLS else None

    def counted(query, cell_id) -> dict[str, tuple]:
        query = query.group_by(cell_id)
        rows = session.execute(query if named is None else query.where(cell_id.in_(named)))
        return {row[0]: tuple(row[1:]) for row in rows}

    queued = func.sum(case((Episode.state == EpisodeState.QUEUED, 1), else_=0))
    episodes = counted(select(Run.cell_id, func.count(Episode.id), queued).join(Run, Episode.run_id == Run.id)
                       .where(Run.kind == "dev"), Run.cell_id)
    versions = counted(select(ProgramVersion.cell_id, func.count(ProgramVersion.id)), ProgramVersion.cell_id)
    states = {}
    for cell in cells:
        (used, waiting), (made,) = episodes.get(cell.id, (0, 0)), versions.get(cell.id, (0,))
        states[cell.id] = Development(episodes=Allowance(cell.dev_episode_budget, used),
                                      versions=Allowance(cell.dev_version_budget, made), queued=waiting,
                                      queue_cap=QUEUE_CAP, feedback=cell.dev_feedback)
    return states


def lock(session: Session, cell_id: str) -> Cell:
    """The cell, fresh, its row locked until the transaction ends. A no-op update is the lock on both
    databases: PostgreSQL locks the row; SQLite takes its write lock before this transaction reads."""
    touched = session.execute(update(Cell).where(Cell.id == cell_id)
                              .values(dev_episode_budget=Cell.dev_episode_budget)).rowcount
    if touched != 1:
        raise NotFound(f"cell {cell_id!r} not found")
    return session.get(Cell, cell_id, populate_existing=True)


def reserve_episodes(session: Session, cell_id: str, count: int) -> Cell:
    """Lock the cell and make sure `count` more development episodes fit; raises 429 (409 if frozen)."""
    cell = _open(session, cell_id)
    state = development(session, cell)
    if count > state.episodes.left:
        raise TooMany(f"the development episode budget of cell {cell.id} is spent: {state.episodes.used} of "
                      f"{state.episodes.budget} used, {count} more asked", budget="episodes",
                      left=state.episodes.left)
    if state.queued + count > state.queue_cap:
        raise TooMany(f"cell {cell.id} has {state.queued} development episodes waiting and at most "
                      f"{state.queue_cap} may wait at once: wait for some to finish", budget="queue",
                      left=max(state.queue_cap - state.queued, 0))
    return cell


def reserve_version(session: Session, cell_id: str) -> Cell:
    """Lock the cell and make sure one more program version fits; raises 429 (409 if frozen)."""
    cell = _open(session, cell_id)
    state = development(session, cell)
    if state.versions.left < 1:
        raise TooMany(f"the program version budget of cell {cell.id} is spent: {state.versions.used} of "
                      f"{state.versions.budget} used", budget="versions", left=0)
    return cell


def _open(session: Session, cell_id: str) -> Cell:
    cell = lock(session, cell_id)
    if cell.frozen_version_id is not None:
        raise Conflict(f"cell {cell.id} is frozen; development runs are closed and it takes no new versions")
    return cell


def configure(session: Session, cell_id: str, *, episodes: int | None = None, versions: int | None = None,
              feedback: bool | None = None) -> Cell:
    """An admin's settings for a cell's development (None leaves a setting as it is)."""
    cell = lock(session, cell_id)
    if episodes is not None:
        cell.dev_episode_budget = episodes
    if versions is not None:
        cell.dev_version_budget = versions
    if feedback is not None:
        cell.dev_feedback = feedback
    session.flush()
    return cell
