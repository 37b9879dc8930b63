from __future__ import annotations

from fastapi import APIRouter

from server.dependencies import AdminDep, PrincipalDep, SessionDep
from server.errors import NotFound
from server.runs import service
from server.runs.schemas import EpisodeDetail, RunIn, RunOut

router = APIRouter(tags=["runs"])


@router.post("/versions/{version_id}/runs", response_model=RunOut, status_code=202)
def create_dev_run(version_id: int, body: RunIn, session: SessionDep, principal: PrincipalDep):
    """Queue a development run of a version on seeds of its cell's development band."""
    return RunOut.of(service.create_dev_run(session, principal, version_id, body.seeds))


@router.post("/cells/{cell_id}/seal", response_model=RunOut, status_code=202)
def seal(cell_id: str, session: SessionDep, principal: AdminDep):
    """Run the cell's frozen program on its whole sealed band. Outcomes stay hidden until all are in."""
    return RunOut.of(service.create_sealed_run(session, principal, cell_id))


@router.get("/runs", response_model=list[RunOut])
def list_runs(session: SessionDep, principal: PrincipalDep, cell: str | None = None, limit: int = 50):
    return [RunOut.of(r) for r in service.list_runs(session, principal, cell, min(max(limit, 1), 200))]


@router.get("/runs/{run_id}", response_model=RunOut)
def get_run(run_id: int, session: SessionDep, principal: PrincipalDep):
    return RunOut.of(service.get_run(session, principal, run_id))


@router.get("/runs/{run_id}/episodes/{seed}", response_model=EpisodeDetail)
def get_episode(run_id: int, seed: int, session: SessionDep, principal: PrincipalDep):
    """One episode's result with its call trace and printed output."""
    episode = service.get_episode(session, principal, run_id, seed)
    if episode.run.kind == "sealed" and episode.run.finished_at is None:
        raise NotFound(f"run {run_id} is sealed until its band completes")
    return EpisodeDetail.of(episode)
