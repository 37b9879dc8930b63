from __future__ import annotations

import json

from fastapi import APIRouter, Request, Response, status
from fastapi.concurrency import run_in_threadpool

from sandbox.static_check import MAX_SOURCE_BYTES
from server.dependencies import PrincipalDep, SessionDep
from server.errors import Invalid, TooLarge
from server.openapi import errors
from server.params import VersionRef
from server.programs import service
from server.programs.schemas import VersionDetail, VersionIn, VersionOut
from server.routing import OneThreadRoute

router = APIRouter(tags=["programs"], route_class=OneThreadRoute)

# Room for JSON escaping or multipart framing around a program at the size limit.
MAX_BODY_BYTES = 4 * MAX_SOURCE_BYTES + 16 * 1024

SUBMIT_BODIES = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": VersionIn.model_json_schema()},
            "multipart/form-data": {
                "schema": {"type": "object", "properties": {"file": {"type": "string", "format": "binary"}},
                           "required": ["file"]}
            },
            "text/x-python": {"schema": {"type": "string"}},
        },
    }
}


@router.post("/cells/{cell_id}/versions", response_model=VersionOut, status_code=201, openapi_extra=SUBMIT_BODIES,
             responses={200: {"description": "identical source: the existing version", "model": VersionOut},
                        **errors(400, 404, 409, 413, 422, 429)})
async def submit_version(cell_id: str, request: Request, response: Response, session: SessionDep,
                         principal: PrincipalDep):
    """Submit a program version as JSON `{"source": ...}`, a multipart file upload, or raw text. Each new
    version uses one of the cell's version budget (429 when it is spent); identical source does not."""
    source = await _read_source(request)
    version, created = await run_in_threadpool(service.submit, session, principal, cell_id, source)
    if not created:
        response.status_code = status.HTTP_200_OK
    return VersionOut.of(version)


async def _read_source(request: Request) -> str:
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > MAX_BODY_BYTES:
        raise TooLarge(f"request body of {declared} bytes is over the limit; programs may be {MAX_SOURCE_BYTES} bytes")
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type == "multipart/form-data":
        form = await request.form(max_files=1, max_fields=4)
        upload = form.get("file")
        if upload is None or isinstance(upload, str):
            raise Invalid("multipart upload needs a 'file' part holding the program")
        return _decode(await upload.read(MAX_BODY_BYTES + 1))
    body = await _read_limited(request)
    if content_type in ("text/plain", "text/x-python"):
        return _decode(body)
    if content_type not in ("application/json", ""):
        raise Invalid(f"unsupported content type {content_type!r}: send JSON, multipart/form-data or text/x-python")
    try:
        payload = json.loads(body)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise Invalid(f"malformed JSON body: {exc}") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("source"), str):
        raise Invalid("the JSON body must be an object with a string field 'source'")
    return payload["source"]


async def _read_limited(request: Request) -> bytes:
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > MAX_BODY_BYTES:
            raise TooLarge(f"request body is over the limit; programs may be {MAX_SOURCE_BYTES} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


def _decode(data: bytes) -> str:
    if len(data) > MAX_BODY_BYTES:
        raise TooLarge(f"uploaded file is over the limit; programs may be {MAX_SOURCE_BYTES} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise Invalid(f"the program is not valid UTF-8 (byte {exc.start})") from None


@router.get("/cells/{cell_id}/versions", response_model=list[VersionOut], responses=errors(404))
def list_versions(cell_id: str, session: SessionDep, principal: PrincipalDep):
    return [VersionOut.of(v) for v in service.list_versions(session, principal, cell_id)]


@router.post("/versions/{version}/freeze", response_model=VersionOut, responses=errors(404, 409, 422))
def freeze_version(version: VersionRef, session: SessionDep, principal: PrincipalDep):
    """Freeze this version for its cell: its hash is what the sealed evaluation will run."""
    return VersionOut.of(service.freeze(session, principal, version))


@router.get("/versions/{version}", response_model=VersionDetail, responses=errors(404, 422))
def get_version(version: VersionRef, session: SessionDep, principal: PrincipalDep):
    return VersionDetail.of(service.get_version(session, principal, version))
