"""Demonstrations and packs: an upload or an analysis request becomes a job that a worker runs
(worker/ingest.py distils the file into packs and attaches them to the cells whose arm calls for them;
worker/analysis.py runs the code jailed); the server serves the packs to their cells' agents."""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from core import jobs
from core.blobs import BlobStore
from core.models.jobs import Job, JobKind, JobState
from core.models.catalog import Cell, Task
from core.models.packs import Demonstration, Pack
from core.packs import PACKS, building, packs_of, record_jobs  # noqa: F401  (packs_of: the catalog's brief lists them)
from server.auth.service import Principal
from server.catalog import builtin
from server.catalog.service import get_cell, get_task
from server.errors import Conflict, NotFound


def cell_packs_for(session: Session, principal: Principal, cell_id: str) -> list[tuple[int, Pack]]:
    return packs_of(session, get_cell(session, principal, cell_id).id)


def pack_for(session: Session, principal: Principal, cell_id: str, sha256: str) -> Pack:
    for _, pack in cell_packs_for(session, principal, cell_id):
        if pack.sha256 == sha256:
            return pack
    raise NotFound(f"cell {cell_id!r} has no pack {sha256[:16]}")


def pack_file(blobs: BlobStore, pack: Pack, path: str) -> bytes:
    with zipfile.ZipFile(blobs.path(PACKS, pack.sha256, ".zip")) as archive:
        try:
            return archive.read(path)
        except KeyError:
            raise NotFound(f"pack {pack.sha256[:16]} has no file {path!r}") from None


def refuse_empty_archive(session: Session, cell_id: str) -> None:
    """Why a cell without packs has no archive to download (an empty one would look like a success)."""
    cell = session.get(Cell, cell_id)
    state = packs_state(session, cell)
    if state == "building":
        raise Conflict(f"cell {cell_id!r} has no packs yet: they are still being built (a worker is recording "
                       "its task's demonstrations); try again in a few minutes")
    if state == "failed":
        raise NotFound(f"cell {cell_id!r} has no packs: building them failed (an admin can see why)")
    if not cell.demo_tasks:
        raise NotFound(f"cell {cell_id!r} has no packs: its arm ({cell.arm}) gets no demonstrations")
    raise NotFound(f"cell {cell_id!r} has no packs: no demonstrations of its task have been uploaded")


def cell_archive(blobs: BlobStore, cell_id: str, packs: list[tuple[int, Pack]]) -> bytes:
    """Every pack of a cell unpacked under pack_<position>/, with a manifest (deterministic bytes)."""
    buffer = io.BytesIO()
    entries = []
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as out:
        for position, pack in packs:
            with zipfile.ZipFile(blobs.path(PACKS, pack.sha256, ".zip")) as archive:
                for name in sorted(archive.namelist()):
                    _write(out, f"pack_{position}/{name}", archive.read(name))
            entries.append({"directory": f"pack_{position}", "sha256": pack.sha256, "variant": pack.variant,
                            "steps": pack.demonstration.steps})
        _write(out, "manifest.json", json.dumps({"cell": cell_id, "packs": entries}, indent=1, sort_keys=True).encode())
    return buffer.getvalue()


def _write(archive: zipfile.ZipFile, name: str, data: bytes) -> None:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.external_attr = 0o644 << 16
    archive.writestr(info, data)


def enqueue_ingest(session: Session, principal: Principal, task_id: str, upload: str, file_sha256: str) -> Job:
    """Queue the distillation of an uploaded file (staged as <data_dir>/uploads/<upload>) for a worker
    that has the task's backend; the catalog's arm table and the task's axis environments go with it."""
    task = get_task(session, task_id)
    payload = {"upload": upload, "file_sha256": file_sha256, "allowed_envs": _allowed_envs(task.id),
               "arms": {arm: list(entry) for arm, entry in builtin.ARMS.items()}}
    return jobs.enqueue(session, JobKind.INGEST, payload, requires=task.suite.backend, key_id=principal.key_id,
                        task_id=task.id)


BUILTIN_DEMOS = max(count for count, _ in builtin.ARMS.values())  # enough for every arm's cells


def enqueue_builtin_recordings(session: Session, only: set[str] | None = None) -> list[Job]:
    """A fresh deployment's packs: for every built-in task whose cells draw on demonstrations and that has
    none (and no record job pending), queue a `record` job: a worker with the task's backend records its
    scripted demonstrations (the same seeds on every deployment) and ingests them as an upload would be.
    Idempotent; a failed job is tried again at the next start. `only`: these tasks alone."""
    drawing = {task_id for c in builtin.cells() for task_id in c.demo_tasks}
    # Two servers starting at once on one database queue each task once: the second waits on these rows
    # (a write, so that SQLite, which has no row locks, takes its database lock here too).
    session.execute(update(Task).where(Task.id.in_(sorted(drawing))).values(horizon=Task.horizon))
    recorded = set(session.scalars(select(Demonstration.task_id).distinct()))
    pending = {job.task_id for job in building(session, sorted(drawing))}
    queued = []
    for task in builtin.TASKS:
        if task.id not in drawing or task.id in recorded or task.id in pending or (only and task.id not in only):
            continue
        if not task.scripted_demos:  # the rig's: teleoperated on the hardware, then uploaded
            continue
        payload = {"count": BUILTIN_DEMOS, "allowed_envs": _allowed_envs(task.id),
                   "arms": {arm: list(entry) for arm, entry in builtin.ARMS.items()}}
        queued.append(jobs.enqueue(session, JobKind.RECORD, payload, requires=builtin.backend_of(task),
                                   task_id=task.id))
    return queued


@dataclass(frozen=True)
class BuiltinProgress:
    """Where a fresh deployment's built-in packs stand: each task's latest record job."""

    jobs: list[Job]

    def of(self, state: str) -> list[Job]:
        return [job for job in self.jobs if job.state == state]

    @property
    def finished(self) -> bool:
        return all(job.state in JobState.FINISHED for job in self.jobs)

    def line(self) -> str:
        done, leased, queued, failed = (self.of(s) for s in (JobState.DONE, JobState.LEASED, JobState.QUEUED,
                                                             JobState.FAILED))
        parts = [f"built-in packs: {len(done)} of {len(self.jobs)} tasks ready"]
        if leased:
            parts.append("recording " + ", ".join(f"{j.task_id} ({j.lease_owner})" for j in leased))
        if queued:
            parts.append(f"{len(queued)} queued")
        if failed:
            parts.append("failed: " + ", ".join(j.task_id for j in failed) + " (GET /api/v1/jobs/{id} says why)")
        return "; ".join(parts)


def packs_state(session: Session, cell) -> str | None:
    """Why a cell that draws on demonstrations has no packs yet: "building" (a record job of its task is
    pending), "failed" (the latest one failed); None when it has packs or draws on none."""
    if not cell.demo_tasks or packs_of(session, cell.id):
        return None
    if building(session, cell.demo_tasks):
        return "building"
    latest = [job for job in record_jobs(session) if job.task_id in cell.demo_tasks]
    return "failed" if any(job.state == JobState.FAILED for job in latest) else None


def builtin_progress(session: Session) -> BuiltinProgress:
    return BuiltinProgress(record_jobs(session))


def _allowed_envs(task_id: str) -> list[str]:
    return sorted({a.env_name for t in builtin.TASKS if t.id == task_id for a in t.axes.values() if a.env_name})


def enqueue_analysis(session: Session, principal: Principal, cell_id: str, code: str) -> Job:
    """Queue the caller's analysis code on its cell's packs (run jailed by a worker, the packs read-only)."""
    cell = get_cell(session, principal, cell_id)
    return jobs.enqueue(session, JobKind.ANALYSIS, {"code": code}, key_id=principal.key_id, cell_id=cell.id)


def list_demonstrations(session: Session, task_id: str) -> list[Demonstration]:
    get_task(session, task_id)
    return list(session.scalars(select(Demonstration).where(Demonstration.task_id == task_id).order_by(Demonstration.id)))
