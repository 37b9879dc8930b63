from __future__ import annotations

from fastapi import APIRouter

from server.auth import service
from server.auth.schemas import KeyIn, KeyOut, NewKeyOut, WhoAmI
from server.dependencies import AdminDep, PrincipalDep, SessionDep
from server.openapi import errors
from server.routing import OneThreadRoute

router = APIRouter(tags=["keys"], route_class=OneThreadRoute)


@router.post("/keys", response_model=NewKeyOut, status_code=201, responses=errors(400, 403, 404, 422))
def create_key(body: KeyIn, session: SessionDep, _: AdminDep):
    """Create an API key. The secret is in the response and nowhere else."""
    key, plaintext = service.create_key(session, body.role, body.cells, body.name)
    return NewKeyOut(**KeyOut.of(key).model_dump(), key=plaintext)


@router.get("/keys", response_model=list[KeyOut], responses=errors(403))
def list_keys(session: SessionDep, _: AdminDep):
    return [KeyOut.of(k) for k in service.list_keys(session)]


@router.get("/me", response_model=WhoAmI, responses=errors())
def whoami(principal: PrincipalDep):
    return WhoAmI(key_id=principal.key_id, role=principal.role, cells=sorted(principal.cell_ids))
