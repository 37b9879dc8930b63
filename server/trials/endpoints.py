from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path

from server.dependencies import PrincipalDep, SessionDep
from server.openapi import errors
from server.params import MAX_INT
from server.trials import service
from server.trials.schemas import BandOut, JudgmentIn, band_out

router = APIRouter(tags=["trials"])
Number = Annotated[int, Path(ge=0, le=MAX_INT, description="a trial's number (its episode's seed)")]


@router.get("/cells/{cell_id}/trials", response_model=BandOut, responses=errors(404))
def get_band(cell_id: str, session: SessionDep, principal: PrincipalDep):
    """A human-judged cell's sealed band, trial by trial (admins and the cell's judges)."""
    return band_out(service.band(session, principal, cell_id))


@router.post("/cells/{cell_id}/trials/{number}/confirm", response_model=BandOut, responses=errors(404, 409, 422))
def confirm(cell_id: str, number: Number, session: SessionDep, principal: PrincipalDep):
    """The operator has arranged the trial's scene: its episode is queued for the rig."""
    service.confirm(session, principal, cell_id, number)
    return band_out(service.band(session, principal, cell_id))


@router.post("/cells/{cell_id}/trials/{number}/judgment", response_model=BandOut,
             responses=errors(400, 403, 404, 409, 422))
def judge(cell_id: str, number: Number, body: JudgmentIn, session: SessionDep, principal: PrincipalDep):
    """A judge marks a trial that has run (once). A key that developed or froze the cell may not (403)."""
    service.judge(session, principal, cell_id, number, body.success, body.note)
    return band_out(service.band(session, principal, cell_id))
