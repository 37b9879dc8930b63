from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from core.packs import UPLOADS
from server.catalog.service import get_task
from server.dependencies import AdminDep, PrincipalDep, SessionDep
from server.errors import Invalid, TooLarge
from server.jobs.schemas import JobOut
from server.jobs.service import job_out
from server.openapi import errors
from server.packs import service
from server.packs.schemas import AnalysisIn, DemonstrationOut, PackOut
from server.routing import OneThreadRoute

router = APIRouter(tags=["demonstrations and packs"], route_class=OneThreadRoute)

MEDIA = {".png": "image/png", ".json": "application/json", ".npy": "application/octet-stream"}
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _blobs(request: Request):
    from core.blobs import BlobStore

    return BlobStore(request.app.state.settings.data_dir)


@router.post("/tasks/{task_id}/demonstrations", response_model=JobOut, status_code=202,
             responses=errors(403, 404, 413, 422), openapi_extra={"requestBody": {"required": True, "content": {
                 "application/x-hdf5": {"schema": {"type": "string", "format": "binary"}}}}})
async def upload_demonstrations(task_id: str, request: Request, session: SessionDep, principal: AdminDep):
    """Upload an HDF5 file of demonstrations (robomimic/LIBERO layout). The size and the HDF5 signature are
    checked at once; the rest (reading, distilling each demonstration into packs for the task's cells) is a
    job that a worker with the task's backend runs: poll GET /jobs/{id}."""
    settings = request.app.state.settings
    # The database work goes to threads: on the event loop, a wait for SQLite's write lock would hold
    # every other request, the lock holder's among them.
    await run_in_threadpool(get_task, session, task_id)  # a 404 before the body is read
    upload, sha256 = await _receive(request, settings.data_dir, settings.max_upload_bytes)
    try:
        job = await run_in_threadpool(service.enqueue_ingest, session, principal, task_id, upload.name, sha256)
    except BaseException:
        upload.unlink(missing_ok=True)
        raise
    return await run_in_threadpool(job_out, session, _blobs(request), job, principal)


async def _receive(request: Request, data_dir: Path, limit: int) -> tuple[Path, str]:
    """Stream the body to a temporary file, hashing it, refusing it past the limit."""
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > limit:
        raise TooLarge(f"the file is {declared} bytes; uploads may be {limit} bytes")
    staging = Path(data_dir) / UPLOADS  # where the ingest job's worker reads it (the data directory is shared)
    staging.mkdir(parents=True, exist_ok=True)
    digest, size = hashlib.sha256(), 0
    fd, name = tempfile.mkstemp(dir=staging, suffix=".hdf5")
    path = Path(name)
    try:
        with os.fdopen(fd, "wb") as out:
            async for chunk in request.stream():
                size += len(chunk)
                if size > limit:
                    raise TooLarge(f"the file is over the upload limit of {limit} bytes")
                digest.update(chunk)
                out.write(chunk)
        with path.open("rb") as check:
            if check.read(8) != HDF5_SIGNATURE:
                raise Invalid("the body is not an HDF5 file (send the .hdf5 file itself as the request body)")
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return path, digest.hexdigest()


@router.get("/tasks/{task_id}/demonstrations", response_model=list[DemonstrationOut], responses=errors(403, 404))
def list_demonstrations(task_id: str, session: SessionDep, _: AdminDep):
    return [DemonstrationOut.of(d) for d in service.list_demonstrations(session, task_id)]


@router.get("/cells/{cell_id}/packs", response_model=list[PackOut], responses=errors(404))
def list_packs(cell_id: str, session: SessionDep, principal: PrincipalDep):
    return [PackOut.of(position, pack) for position, pack in service.cell_packs_for(session, principal, cell_id)]


@router.get("/cells/{cell_id}/packs.zip", response_class=Response, responses=errors(404, 409))
def download_cell_packs(cell_id: str, request: Request, session: SessionDep, principal: PrincipalDep):
    """Every pack of the cell in one archive: pack_<i>/ directories and a manifest. A cell without packs
    is no archive: 409 while its packs are still being built (try again later), 404 if it has none."""
    packs = service.cell_packs_for(session, principal, cell_id)
    if not packs:
        service.refuse_empty_archive(session, cell_id)
    data = service.cell_archive(_blobs(request), cell_id, packs)
    return Response(data, media_type="application/zip",
                    headers={"Content-Disposition": f'attachment; filename="{cell_id}-packs.zip"'})


@router.get("/cells/{cell_id}/packs/{sha256}", response_class=Response, responses=errors(404))
def download_pack(cell_id: str, sha256: str, request: Request, session: SessionDep, principal: PrincipalDep):
    pack = service.pack_for(session, principal, cell_id, sha256)
    return Response(_blobs(request).read(service.PACKS, pack.sha256, ".zip"), media_type="application/zip",
                    headers={"Content-Disposition": f'attachment; filename="{pack.sha256}.zip"'})


@router.get("/cells/{cell_id}/packs/{sha256}/files/{path:path}", response_class=Response, responses=errors(404))
def pack_file(cell_id: str, sha256: str, path: str, request: Request, session: SessionDep, principal: PrincipalDep):
    """One file of a pack (keyframe images, the event table, the state path...)."""
    pack = service.pack_for(session, principal, cell_id, sha256)
    return Response(service.pack_file(_blobs(request), pack, path), media_type=MEDIA.get(Path(path).suffix,
                                                                                        "application/octet-stream"))


MAX_ANALYSIS_CODE = 64 * 1024


@router.post("/cells/{cell_id}/packs/analysis", response_model=JobOut, status_code=202,
             responses=errors(400, 404, 413, 422))
def analyze_packs(cell_id: str, body: AnalysisIn, request: Request, session: SessionDep, principal: PrincipalDep):
    """Run Python on the cell's packs in the jail: they are the working directory (pack_0/, ...),
    read-only. A job that a worker runs: poll GET /jobs/{id}; its result holds the printed output and
    the images (show(array), or matplotlib figures)."""
    if len(body.code.encode()) > MAX_ANALYSIS_CODE:
        raise TooLarge(f"analysis code may be {MAX_ANALYSIS_CODE} bytes")
    job = service.enqueue_analysis(session, principal, cell_id, body.code)
    return job_out(session, _blobs(request), job, principal)
