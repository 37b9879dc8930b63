from __future__ import annotations

from fastapi import APIRouter

from server.catalog import brief, service
from server.catalog.schemas import BriefOut, CellOut, TaskOut
from server.dependencies import PrincipalDep, SessionDep
from server.packs.service import packs_of

router = APIRouter(tags=["catalog"])


@router.get("/tasks", response_model=list[TaskOut])
def list_tasks(session: SessionDep, _: PrincipalDep):
    return [TaskOut.of(t) for t in service.list_tasks(session)]


@router.get("/tasks/{task_id}", response_model=TaskOut)
def get_task(task_id: str, session: SessionDep, _: PrincipalDep):
    return TaskOut.of(service.get_task(session, task_id))


@router.get("/cells", response_model=list[CellOut])
def list_cells(session: SessionDep, principal: PrincipalDep):
    return [CellOut.of(c) for c in service.list_cells(session, principal)]


@router.get("/cells/{cell_id}", response_model=CellOut)
def get_cell(cell_id: str, session: SessionDep, principal: PrincipalDep):
    return CellOut.of(service.get_cell(session, principal, cell_id))


@router.get("/cells/{cell_id}/brief", response_model=BriefOut)
def get_brief(cell_id: str, session: SessionDep, principal: PrincipalDep):
    cell = service.get_cell(session, principal, cell_id)
    packs = packs_of(session, cell.id)
    return BriefOut(cell=cell.id, intent=cell.intent, cameras=cell.task.cameras, horizon=cell.task.horizon,
                    dev_seeds=(cell.dev_seed_lo, cell.dev_seed_hi), budgets=cell.budgets,
                    packs=[p.sha256 for _, p in packs], text=brief.render(cell, packs))
