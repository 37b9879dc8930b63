"""Jobs as the API shows them: scoped (an agent key sees only the jobs it started; admins all), and a
finished job's result rendered from the rows and blobs the worker wrote."""

from __future__ import annotations

import base64
from datetime import timedelta

from sqlalchemy import select
from sqlalchemy.orm import Session

from core import jobs
from core.blobs import BlobStore
from core.database import utcnow
from core.models.jobs import Job, JobKind, JobState
from core.models.packs import Demonstration
from core.packs import ANALYSIS_IMAGES
from server.auth.service import Principal
from server.errors import NotFound
from server.jobs.schemas import JobOut, StartFramesOut
from server.packs.schemas import AnalysisImage, AnalysisOut, DemonstrationOut, IngestOut


START_FRAMES_RETRY = timedelta(minutes=5)  # a failed render is shown for this long before it is tried again


def get_job(session: Session, principal: Principal, job_id: int) -> Job:
    job = session.get(Job, job_id)
    if job is None or not (principal.is_admin or job.created_by_key_id == principal.key_id):
        raise NotFound(f"job {job_id} not found")
    return job


def job_out(session: Session, blobs: BlobStore, job: Job, principal: Principal) -> JobOut:
    """The job as this caller may see it: which worker ran it (and what it carried) is for admins, as an
    episode's environment is."""
    result = None
    if job.state == JobState.DONE and job.result is not None:
        result = (_ingest_result(session, job.result) if job.kind in (JobKind.INGEST, JobKind.RECORD)
                  else StartFramesOut(rendered=job.result["rendered"]) if job.kind == JobKind.START_FRAMES
                  else _analysis_result(blobs, job.result))
    return JobOut(id=job.id, kind=job.kind, state=job.state, attempt=job.attempt, task=job.task_id, cell=job.cell_id,
                  created_at=job.created_at, started_at=job.started_at, finished_at=job.finished_at,
                  error=job.error if job.state == JobState.FAILED else None, result=result,
                  worker=(job.result or {}).get("worker") if principal.is_admin else None)


def _ingest_result(session: Session, result: dict) -> IngestOut:
    ids = list(result.get("demonstrations", []))
    rows = {d.id: d for d in session.scalars(select(Demonstration).where(Demonstration.id.in_(ids)))}
    return IngestOut(file_sha256=result["file_sha256"], cells=result.get("cells", []),
                     demonstrations=[DemonstrationOut.of(rows[i]) for i in ids if i in rows])


def _analysis_result(blobs: BlobStore, result: dict) -> AnalysisOut:
    images = [AnalysisImage(name=i["name"], png_base64=base64.b64encode(blobs.read(ANALYSIS_IMAGES, i["sha256"],
                                                                                   ".png")).decode())
              for i in result.get("images", [])]
    return AnalysisOut(exit_reason=result["exit_reason"], output=result["output"], error=result.get("error"),
                       images=images)


def request_start_frames(session: Session, task_id: str, backend: str, frames: list[dict]) -> Job:
    """The task's start_frames job: the one pending (or failed a moment ago), else a new one for `frames`.
    Two callers at once may both queue one; the renders are deterministic and written atomically, so
    the second only repeats the work."""
    latest = session.scalars(select(Job).where(Job.kind == JobKind.START_FRAMES, Job.task_id == task_id)
                             .order_by(Job.id.desc()).limit(1)).first()
    if latest is not None and (latest.state in JobState.PENDING or (
            latest.state == JobState.FAILED and latest.finished_at and utcnow() - latest.finished_at < START_FRAMES_RETRY)):
        return latest
    return jobs.enqueue(session, JobKind.START_FRAMES, {"frames": frames}, requires=backend, task_id=task_id)
