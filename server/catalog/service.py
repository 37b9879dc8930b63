from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.auth.service import Principal, scoped
from server.catalog import builtin
from core.models.catalog import Cell, Suite, Task
from core.models.runs import Worker
from server.errors import NotFound


def sync_builtin(session: Session) -> None:
    """Insert or update the built-in suites, tasks and cells (idempotent; run by `encore serve`)."""
    for s in builtin.SUITES:
        session.merge(Suite(id=s.id, name=s.name, backend=s.backend, description=s.description))
    for t in builtin.TASKS:
        session.merge(Task(id=t.id, suite_id=t.suite_id, env_name=t.env_name, intent=t.intent, horizon=t.horizon,
                           cameras=t.cameras, notes=builtin.task_notes(t), objects=t.objects, judge=t.judge))
    session.flush()
    for c in builtin.cells():
        _check_bands(c.id, c.dev_band, c.sealed_band)
        cell = session.get(Cell, c.id)
        if cell is None:  # a new cell's development budget; an admin's later settings stay
            cell = Cell(id=c.id, dev_episode_budget=c.dev_episodes, dev_version_budget=c.dev_versions)
        cell.task_id, cell.axis, cell.arm, cell.intent = c.task_id, c.axis, c.arm, c.intent
        cell.scene, cell.budgets, cell.env_name, cell.demo_tasks = c.scene, c.budgets, c.env_name, c.demo_tasks
        cell.dev_seed_lo, cell.dev_seed_hi = c.dev_band
        cell.sealed_seed_lo, cell.sealed_seed_hi = c.sealed_band
        session.add(cell)


def _check_bands(cell_id: str, dev: tuple[int, int], sealed: tuple[int, int]) -> None:
    if dev[0] > dev[1] or sealed[0] > sealed[1] or not (dev[1] < sealed[0] or sealed[1] < dev[0]):
        raise ValueError(f"cell {cell_id}: development band {dev} and sealed band {sealed} must be disjoint ranges")


def list_tasks(session: Session, principal: Principal) -> list[Task]:
    """The tasks the caller may see: all of them for an admin, an agent's own cells' tasks otherwise."""
    query = select(Task).order_by(Task.id)
    if not principal.is_admin:
        query = query.where(Task.id.in_(select(Cell.task_id).where(Cell.id.in_(principal.cell_ids))))
    return list(session.scalars(query))


def get_task(session: Session, task_id: str, principal: Principal | None = None) -> Task:
    """The task; for a caller (`principal`), only if one of its cells is of it. Otherwise 404."""
    task = session.get(Task, task_id)
    scoped = principal is not None and not principal.is_admin
    if task is None or (scoped and not any(c.task_id == task.id for c in list_cells(session, principal))):
        raise NotFound(f"task {task_id!r} not found")
    return task


def list_cells(session: Session, principal: Principal) -> list[Cell]:
    return list(session.scalars(scoped(select(Cell), Cell.id, principal).order_by(Cell.id)))


def get_cell(session: Session, principal: Principal, cell_id: str) -> Cell:
    """The cell, if the caller may see it; otherwise 404 (an agent learns nothing of other cells)."""
    cell = session.get(Cell, cell_id) if principal.can_see(cell_id) else None
    if cell is None:
        raise NotFound(f"cell {cell_id!r} not found")
    return cell


def declared_arms(session: Session, backend: str, env_name: str) -> dict | None:
    """What the workers with this backend declare of its arms (their descriptor's `limits`, as the latest
    to register reported them), with a task's own facts (by env_name) over the backend's; None if no
    worker with the backend has registered."""
    for worker in session.scalars(select(Worker).order_by(Worker.started_at.desc())):
        facts = ((worker.info or {}).get("arms") or {}).get(backend)
        if facts:
            return {k: v for k, v in facts.items() if k != "by_env"} | (facts.get("by_env") or {}).get(env_name, {})
    return None


def arms_of(session: Session, cell: Cell) -> dict | None:
    return declared_arms(session, cell.task.suite.backend, cell.env_name or cell.task.env_name)
