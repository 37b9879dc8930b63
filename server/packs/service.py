"""Demonstrations and packs: an upload or an analysis request becomes a job that a worker runs
(worker/ingest.py distils the file into packs and attaches them to the cells whose arm calls for them;
worker/analysis.py runs the code jailed); the server serves the packs to their cells' agents."""

from __future__ import annotations

import io
import json
import zipfile

from sqlalchemy import select
from sqlalchemy.orm import Session

from core import jobs
from core.blobs import BlobStore
from core.models.jobs import Job, JobKind
from core.models.packs import Demonstration, Pack
from core.packs import PACKS, packs_of  # noqa: F401  (packs_of: the catalog's brief lists them)
from server.auth.service import Principal
from server.catalog import builtin
from server.catalog.service import get_cell, get_task
from server.errors import NotFound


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
    allowed = sorted({a.env_name for t in builtin.TASKS if t.id == task.id for a in t.axes.values() if a.env_name})
    payload = {"upload": upload, "file_sha256": file_sha256, "allowed_envs": allowed,
               "arms": {arm: list(entry) for arm, entry in builtin.ARMS.items()}}
    return jobs.enqueue(session, JobKind.INGEST, payload, requires=task.suite.backend, key_id=principal.key_id,
                        task_id=task.id)


def enqueue_analysis(session: Session, principal: Principal, cell_id: str, code: str) -> Job:
    """Queue the caller's analysis code on its cell's packs (run jailed by a worker, the packs read-only)."""
    cell = get_cell(session, principal, cell_id)
    return jobs.enqueue(session, JobKind.ANALYSIS, {"code": code}, key_id=principal.key_id, cell_id=cell.id)


def list_demonstrations(session: Session, task_id: str) -> list[Demonstration]:
    get_task(session, task_id)
    return list(session.scalars(select(Demonstration).where(Demonstration.task_id == task_id).order_by(Demonstration.id)))
