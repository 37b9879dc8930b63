from __future__ import annotations

from fastapi import APIRouter

from server.agents import service
from server.agents.schemas import SessionDetail, SessionIn, SessionOut
from server.dependencies import AdminDep, PrincipalDep, SessionDep
from server.openapi import errors
from server.params import RowId
from server.routing import OneThreadRoute

router = APIRouter(tags=["agent sessions"], route_class=OneThreadRoute)


@router.post("/cells/{cell_id}/agent-sessions", response_model=SessionOut, status_code=202,
             responses=errors(400, 403, 404, 409, 422))
def start_session(cell_id: str, body: SessionIn, session: SessionDep, principal: AdminDep):
    """Queue a fresh agent (Anthropic Messages API) to develop this cell; a runner picks it up."""
    return SessionOut.of(service.create(session, principal, cell_id, body.model, body.limits), principal)


@router.get("/agent-sessions", response_model=list[SessionOut], responses=errors())
def list_sessions(session: SessionDep, principal: PrincipalDep, cell: str | None = None):
    return [SessionOut.of(a, principal) for a in service.list_sessions(session, principal, cell)]


@router.get("/agent-sessions/{session_id}", response_model=SessionDetail, responses=errors(404, 422))
def get_session(session_id: RowId, session: SessionDep, principal: PrincipalDep):
    """The session with its transcript (images noted by size), token counts and cost."""
    return SessionDetail.of(service.get(session, principal, session_id), principal)


@router.post("/agent-sessions/{session_id}/stop", response_model=SessionOut, responses=errors(403, 404, 409, 422))
def stop_session(session_id: RowId, session: SessionDep, principal: AdminDep):
    return SessionOut.of(service.request_stop(session, principal, session_id), principal)
