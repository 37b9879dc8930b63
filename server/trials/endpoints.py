from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Request
from fastapi.responses import FileResponse

from core.blobs import MEDIA_CACHE, BlobStore

from server.dependencies import PrincipalDep, SessionDep
from server.openapi import errors
from server.params import MAX_INT
from server.routing import OneThreadRoute
from server.trials import service
from server.trials.schemas import BandOut, JudgmentIn, band_out

router = APIRouter(tags=["trials"], route_class=OneThreadRoute)
Number = Annotated[int, Path(ge=0, le=MAX_INT, description="a trial's number (its episode's seed)")]
FrameSha = Annotated[str, Path(pattern=r"^[0-9a-f]{64}$", description="a frame's sha256, as the initial state lists it")]


@router.get("/cells/{cell_id}/trials", response_model=BandOut, responses=errors(404))
def get_band(cell_id: str, session: SessionDep, principal: PrincipalDep):
    """A human-judged cell's sealed band, trial by trial (admins and the cell's judges)."""
    return band_out(service.band(session, principal, cell_id), principal)


@router.post("/cells/{cell_id}/trials/{number}/confirm", response_model=BandOut, responses=errors(404, 409, 422))
def confirm(cell_id: str, number: Number, session: SessionDep, principal: PrincipalDep):
    """The operator has arranged the trial's scene: its episode is queued for the rig."""
    service.confirm(session, principal, cell_id, number)
    return band_out(service.band(session, principal, cell_id), principal)


@router.post("/cells/{cell_id}/trials/{number}/judgment", response_model=BandOut,
             responses=errors(400, 403, 404, 409, 422))
def judge(cell_id: str, number: Number, body: JudgmentIn, session: SessionDep, principal: PrincipalDep):
    """A judge marks a trial that has run (once). A key that developed or froze the cell may not (403)."""
    service.judge(session, principal, cell_id, number, body.success, body.note)
    return band_out(service.band(session, principal, cell_id), principal)


@router.get("/cells/{cell_id}/trials/{number}/frames/{sha256}", response_class=FileResponse,
            responses={200: {"content": {"image/jpeg": {}}, "description": "a camera's frame before the program (RGB)"},
                       **errors(404, 422)})
def get_initial_frame(cell_id: str, number: Number, sha256: FrameSha, request: Request, session: SessionDep,
                      principal: PrincipalDep):
    """A frame of the trial's recorded initial state, by the sha256 its `initial_state` lists."""
    path = service.initial_frame(session, principal, BlobStore(request.app.state.settings.data_dir), cell_id, number,
                                 sha256)
    return FileResponse(path, media_type="image/jpeg", headers={"Cache-Control": MEDIA_CACHE})
