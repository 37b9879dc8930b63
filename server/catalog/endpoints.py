from __future__ import annotations

from fastapi import APIRouter

from server.catalog import brief, development, service
from server.catalog.schemas import BriefOut, CellOut, DevelopmentIn, DevelopmentOut, TaskOut
from server.dependencies import AdminDep, PrincipalDep, SessionDep
from server.openapi import errors
from server.packs.service import packs_of, packs_state
from server.routing import OneThreadRoute

router = APIRouter(tags=["catalog"], route_class=OneThreadRoute)


@router.get("/tasks", response_model=list[TaskOut], responses=errors())
def list_tasks(session: SessionDep, principal: PrincipalDep):
    """The tasks of the caller's cells (every task for an admin)."""
    return [TaskOut.of(t, principal) for t in service.list_tasks(session, principal)]


@router.get("/tasks/{task_id}", response_model=TaskOut, responses=errors(404))
def get_task(task_id: str, session: SessionDep, principal: PrincipalDep):
    return TaskOut.of(service.get_task(session, task_id, principal), principal)


@router.get("/cells", response_model=list[CellOut], responses=errors())
def list_cells(session: SessionDep, principal: PrincipalDep):
    cells = service.list_cells(session, principal)
    states = development.developments(session, cells)
    return [CellOut.of(cell, states[cell.id]) for cell in cells]


@router.get("/cells/{cell_id}", response_model=CellOut, responses=errors(404))
def get_cell(cell_id: str, session: SessionDep, principal: PrincipalDep):
    """The cell, with what its development budget has left."""
    cell = service.get_cell(session, principal, cell_id)
    return CellOut.of(cell, development.development(session, cell))


@router.patch("/cells/{cell_id}/development", response_model=CellOut, responses=errors(400, 403, 404, 422))
def configure_development(cell_id: str, body: DevelopmentIn, session: SessionDep, principal: AdminDep):
    """Set the cell's development budget (episodes, versions) and whether its agents see development
    success (an ablation; off unless set). The brief states what applies."""
    cell = development.configure(session, service.get_cell(session, principal, cell_id).id,
                                 episodes=body.episodes, versions=body.versions, feedback=body.feedback)
    return CellOut.of(cell, development.development(session, cell))


@router.get("/cells/{cell_id}/brief", response_model=BriefOut, responses=errors(404))
def get_brief(cell_id: str, session: SessionDep, principal: PrincipalDep):
    cell = service.get_cell(session, principal, cell_id)
    packs = packs_of(session, cell.id)
    return BriefOut(cell=cell.id, intent=cell.intent, cameras=cell.task.cameras, horizon=cell.task.horizon,
                    dev_seeds=(cell.dev_seed_lo, cell.dev_seed_hi), budgets=cell.budgets,
                    packs=[p.sha256 for _, p in packs], text=brief.render(cell, packs, packs_state(session, cell), service.arms_of(session, cell)),
                    development=DevelopmentOut.of(development.development(session, cell)))
