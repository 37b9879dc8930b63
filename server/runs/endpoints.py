from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Request
from fastapi.responses import FileResponse

from core.blobs import FRAME_SUFFIX, FRAMES, MEDIA_CACHE, BlobStore
from server.dependencies import AdminDep, PrincipalDep, SessionDep
from server.errors import NotFound
from server.openapi import errors
from server.params import Limit, RowId, Seed, VersionRef
from server.routing import OneThreadRoute
from server.runs import service
from server.runs.schemas import EpisodeDetail, RunIn, RunOut
from server.runs.visibility import released, visible_episode, visible_frame, visible_run

router = APIRouter(tags=["runs"], route_class=OneThreadRoute)
FrameSha = Annotated[str, Path(pattern=r"^[0-9a-f]{64}$", description="a frame's sha256, as the trace lists it")]


@router.post("/versions/{version}/runs", response_model=RunOut, status_code=202,
             responses=errors(400, 404, 409, 422, 429))
def create_dev_run(version: VersionRef, body: RunIn, session: SessionDep, principal: PrincipalDep):
    """Queue a development run of a version on seeds of its cell's development band, within the cell's
    development budget (429 when a budget or the cell's queue is spent)."""
    return visible_run(principal, service.create_dev_run(session, principal, version, body.seeds))


@router.post("/cells/{cell_id}/seal", response_model=RunOut, status_code=202, responses=errors(403, 404, 409))
def seal(cell_id: str, session: SessionDep, principal: AdminDep):
    """Run the cell's frozen program on its whole sealed band. Outcomes stay hidden until all are in."""
    return visible_run(principal, service.create_sealed_run(session, principal, cell_id))


@router.get("/runs", response_model=list[RunOut], responses=errors(422))
def list_runs(session: SessionDep, principal: PrincipalDep, cell: str | None = None, limit: Limit = 50):
    return [visible_run(principal, r) for r in service.list_runs(session, principal, cell, limit)]


@router.get("/runs/{run_id}", response_model=RunOut, responses=errors(404, 422))
def get_run(run_id: RowId, session: SessionDep, principal: PrincipalDep):
    return visible_run(principal, service.get_run(session, principal, run_id, summary=True))


def _episode(session, principal, run_id: int, seed: int):
    episode = service.get_episode(session, principal, run_id, seed)
    if not released(episode.run):
        raise NotFound(f"run {run_id} is sealed until its band completes")
    return episode


@router.get("/runs/{run_id}/episodes/{seed}", response_model=EpisodeDetail, responses=errors(404, 422))
def get_episode(run_id: RowId, seed: Seed, session: SessionDep, principal: PrincipalDep):
    """One episode's result with its call trace and printed output."""
    episode = _episode(session, principal, run_id, seed)
    return visible_episode(principal, episode.run, episode)


@router.get("/runs/{run_id}/episodes/{seed}/frames/{sha256}", response_class=FileResponse,
            responses={200: {"content": {"image/jpeg": {}}, "description": "the frame as the program got it (RGB)"},
                       **errors(404, 422)})
def get_frame(run_id: RowId, seed: Seed, sha256: FrameSha, request: Request, session: SessionDep,
              principal: PrincipalDep):
    """A frame the episode's program captured, by the sha256 its trace lists (`"frame"` of a capture)."""
    episode = _episode(session, principal, run_id, seed)
    path = BlobStore(request.app.state.settings.data_dir).path(FRAMES, sha256, FRAME_SUFFIX)
    if not visible_frame(principal, episode.run, episode, sha256) or not path.exists():
        raise NotFound(f"episode {seed} of run {run_id} has no frame {sha256[:16]}")
    return FileResponse(path, media_type="image/jpeg", headers={"Cache-Control": MEDIA_CACHE})
