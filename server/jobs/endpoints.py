from __future__ import annotations

from fastapi import APIRouter, Request

from core.blobs import BlobStore
from server.dependencies import PrincipalDep, SessionDep
from server.jobs.schemas import JobOut
from server.jobs.service import get_job, job_out
from server.openapi import errors
from server.params import RowId
from server.routing import OneThreadRoute

router = APIRouter(tags=["jobs"], route_class=OneThreadRoute)


@router.get("/jobs/{job_id}", response_model=JobOut, responses=errors(404))
def read_job(job_id: RowId, request: Request, session: SessionDep, principal: PrincipalDep):
    """A job's state; when done, its result (an upload's demonstrations and cells, an analysis run's
    output and images); when failed, why. An agent key sees only the jobs it started."""
    job = get_job(session, principal, job_id)
    return job_out(session, BlobStore(request.app.state.settings.data_dir), job, principal)
