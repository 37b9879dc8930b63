"""Packs in the database and the blob store, as the server (which serves them) and the workers (which
build them from uploads and run analysis code on them) both read them."""

from __future__ import annotations

from sqlalchemy import String, cast, exists, insert, or_, select
from sqlalchemy.orm import Session

from core.models.catalog import Cell
from core.models.jobs import Job, JobKind, JobState
from core.models.packs import Demonstration, Pack, cell_packs

PACKS, DEMOS, UPLOADS, ANALYSIS_IMAGES = "packs", "demos", "uploads", "analysis"


def packs_of(session: Session, cell_id: str) -> list[tuple[int, Pack]]:
    rows = session.execute(select(cell_packs.c.position, Pack).join(Pack, Pack.id == cell_packs.c.pack_id)
                           .where(cell_packs.c.cell_id == cell_id).order_by(cell_packs.c.position))
    return [(position, pack) for position, pack in rows]


def attach(session: Session, task_id: str, arms: dict, builder: str) -> list[str]:
    """Give every cell drawing on this task its first K packs of the arm's variant (never removing any).
    `arms` is the catalog's arm -> (count, variant) table."""
    updated = []
    for cell in session.scalars(select(Cell)):
        if task_id not in (cell.demo_tasks or []):
            continue
        count, variant = arms.get(cell.arm, (0, None))
        have = {pack.id for _, pack in packs_of(session, cell.id)}
        position = len(have)
        for source in cell.demo_tasks:
            demos = session.scalars(select(Demonstration).where(Demonstration.task_id == source)
                                    .order_by(Demonstration.id).limit(count))
            for demo in demos:
                pack = next((p for p in demo.packs if p.variant == variant and p.builder == builder), None)
                if pack is not None and pack.id not in have:
                    session.execute(insert(cell_packs).values(cell_id=cell.id, pack_id=pack.id, position=position))
                    have.add(pack.id)
                    position += 1
                    updated.append(cell.id)
    return sorted(set(updated))


# --- a fresh deployment's built-in packs: recorded and ingested by `record` jobs ------------------------
def building(session: Session, task_ids) -> list[Job]:
    """The pending jobs recording demonstrations of these tasks: the packs of cells drawing on them are
    still being built."""
    if not task_ids:
        return []
    return list(session.scalars(select(Job).where(Job.kind == JobKind.RECORD, Job.state.in_(JobState.PENDING),
                                                  Job.task_id.in_(list(task_ids))).order_by(Job.id)))


def packs_ready():
    """SQL: a cell's packs are not waiting to be built. A cell that draws on demonstrations waits while a
    record job of its task is pending (its episodes stay queued); a cell that draws on none never waits."""
    pending = exists().where(Job.kind == JobKind.RECORD, Job.state.in_(JobState.PENDING), Job.task_id == Cell.task_id)
    return or_(~pending, cast(Cell.demo_tasks, String) == "[]")


def record_jobs(session: Session) -> list[Job]:
    """The latest record job of each task, by task."""
    latest = select(Job.task_id, Job.id).where(Job.kind == JobKind.RECORD).order_by(Job.task_id, Job.id.desc())
    newest = {}
    for task_id, job_id in session.execute(latest):
        newest.setdefault(task_id, job_id)
    return [session.get(Job, job_id) for _, job_id in sorted(newest.items())]
