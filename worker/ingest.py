"""The ingest job: an uploaded demonstration file in, packs out. Read the HDF5 from the data directory,
check that it records the task's environment, distill every demonstration in every variant, store the
pack archives content-addressed, and (in the transaction that records the job's result, so exactly once)
write the Demonstration and Pack rows and attach the packs to the cells whose arm calls for them.

One pipeline: uploads (through this job), a fresh deployment's built-in demonstrations (the record job:
recorded here, then ingested the same way), `encore packs build` and bench/packs.py all use `distill_file`."""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from core import jobs
from core.blobs import BlobStore
from core.models.catalog import Cell, Task
from core.models.packs import Demonstration, Pack
from core.packs import DEMOS, PACKS, UPLOADS, attach
from worker.backends import descriptor
from worker.distill import BUILDER_VERSION
from worker.distill.pack import build_variants
from worker.distill.reader import DemoFileError, read

log = logging.getLogger("encore.ingest")


class Refused(Exception):
    """The file itself is at fault: the job fails at once with this message, and nothing is stored."""


def upload_path(blobs: BlobStore, name: str) -> Path:
    if not name or "/" in name or name.startswith("."):
        raise Refused(f"bad upload name {name!r}")
    return blobs.root / UPLOADS / name


def read_for_task(path: Path, backend: str, env_name: str, allowed_envs=None):
    """The file read for a task, once it is known to be a usable demonstration file recorded for that task's
    simulator and environment (or one of its axes' environments). Raises Refused otherwise."""
    try:
        demo_file = read(path, backend=backend)
    except DemoFileError as exc:
        raise Refused(f"not a usable demonstration file: {exc}") from None
    if demo_file.declared_backend and demo_file.declared_backend != backend:
        raise Refused(f"the file was recorded on {demo_file.declared_backend}, but the task runs on {backend}")
    _check_replay(demo_file, backend)
    allowed = set(allowed_envs or ()) | {env_name}
    if demo_file.task_file is not None:  # LIBERO's own files name a scene class, and their task by its BDDL file
        described = descriptor(backend)
        files = {described.task_file_of(name) for name in allowed} - {None}
        if files and demo_file.task_file not in files:
            raise Refused(f"the file records task file {demo_file.task_file!r}, but the task's is "
                          f"{' or '.join(sorted(files))}")
        return demo_file
    if demo_file.env_name and demo_file.env_name not in allowed:
        raise Refused(f"the file records environment {demo_file.env_name!r}, but the task is {env_name!r}")
    return demo_file


def _check_replay(demo_file, backend: str) -> None:
    """A backend with nothing to replay states on (the rig) takes only files that carry their own views and
    signals: the distiller would otherwise start the backend itself (for the rig, its arms)."""
    from worker.distill.render import needs_replay

    if descriptor(backend).replays_states:
        return
    for demo in demo_file.demos:
        if needs_replay(demo):
            lacking = " and ".join(what for what, has in (("camera frames (obs/<camera>_image)", demo.images),
                                                         ("arm signals (obs/robot<i>_eef_pos, ...)", demo.arms))
                                   if not has)
            raise Refused(f"{demo.key} has no {lacking}; a {backend} demonstration cannot be replayed (there is "
                          "no simulator behind it), so the file must record them step by step")


def distill_file(path: Path, backend: str, env_name: str, intent: str, allowed_envs=None):
    """Every demonstration of the file with its packs in every variant: [(demo, packs)]. Raises Refused
    for a file that is not a usable demonstration file, or one of another environment."""
    demo_file = read_for_task(path, backend, env_name, allowed_envs)
    renderer = _renderer(backend, env_name, demo_file)
    try:  # every pack is built before anything is stored
        return demo_file, [(demo, _distill(demo_file, demo, intent, renderer)) for demo in demo_file.demos]
    finally:
        if renderer is not None:
            renderer.close()


def _renderer(backend: str, env_name: str, demo_file):
    from worker.distill.render import StateRenderer, needs_replay

    if not any(needs_replay(demo) for demo in demo_file.demos):
        return None
    return StateRenderer(backend, env_name)


def _distill(demo_file, demo, intent: str, renderer):
    try:
        return build_variants(demo_file, demo, intent=intent, renderer=renderer)
    except ValueError as exc:  # a demonstration the distiller cannot make a valid pack of
        raise Refused(f"{demo.key}: {exc}") from None


def run(factory, blobs: BlobStore, job: jobs.Claimed) -> bool:
    """Execute an ingest job; True if this attempt recorded its result. Raises Refused (the file's
    fault) or anything else (the worker's)."""
    payload = job.payload
    sha256 = payload["file_sha256"]
    task = _task(factory, job)
    upload = upload_path(blobs, payload["upload"])
    source = upload if upload.exists() else blobs.path(DEMOS, sha256, ".hdf5")  # a previous attempt adopted it
    if not source.exists():
        raise FileNotFoundError(f"the uploaded file {payload['upload']} is gone")
    return _ingest(factory, blobs, job, task, source, upload, sha256)


def run_record(factory, blobs: BlobStore, job: jobs.Claimed) -> bool:
    """Execute a record job (a fresh deployment's built-in packs): record the task's scripted
    demonstrations on this worker's backend (the same seeds everywhere: worker/demos/record.py), then
    ingest the file exactly as an upload. True if this attempt recorded its result."""
    from worker.demos.record import record

    task = _task(factory, job)
    upload = upload_path(blobs, f"record-{job.id}-{job.attempt}.hdf5")
    upload.parent.mkdir(parents=True, exist_ok=True)
    try:
        log.info("job %s: recording %s demonstrations of %s", job.id, job.payload["count"], task.id)
        try:
            episodes = record(task, int(job.payload["count"]), upload, backend=task.backend)
        except RuntimeError as exc:  # the demonstrator fails on this task: deterministic, not worth a retry
            raise Refused(f"recording demonstrations of {task.id} failed: {exc}") from None
        log.info("job %s: recorded %s (seeds %s); distilling", job.id, task.id, ", ".join(str(e.seed) for e in episodes))
        return _ingest(factory, blobs, job, task, upload, upload, _sha256(upload))
    finally:
        upload.unlink(missing_ok=True)


@dataclass(frozen=True)
class _TaskFacts:
    id: str
    backend: str
    env_name: str
    intent: str
    horizon: int


def _task(factory, job: jobs.Claimed) -> _TaskFacts:
    with factory() as session:
        task = session.get(Task, job.task_id)
        if task is None:
            raise Refused(f"task {job.task_id!r} not found")
        return _TaskFacts(task.id, task.suite.backend, task.env_name, task.intent, task.horizon)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _ingest(factory, blobs: BlobStore, job: jobs.Claimed, task: _TaskFacts, source: Path, upload: Path,
            sha256: str) -> bool:
    payload = job.payload
    _, built = distill_file(source, task.backend, task.env_name, task.intent, payload.get("allowed_envs"))
    for _, packs in built:
        for pack in packs:
            blobs.put(PACKS, pack.archive, ".zip")  # content-addressed: harmless if this attempt loses
    if source == upload:
        _keep(blobs, upload, sha256)
    arms = {arm: tuple(entry) for arm, entry in (payload.get("arms") or {}).items()}
    try:
        with factory() as session, session.begin():
            if not jobs.holds(session, job):
                return False
            rows = [_store(session, job.task_id, demo, packs, sha256) for demo, packs in built]
            session.flush()
            attach(session, job.task_id, arms, BUILDER_VERSION)
            cells = sorted(c.id for c in session.scalars(select(Cell)) if job.task_id in (c.demo_tasks or []))
            result = {"file_sha256": sha256, "demonstrations": [r.id for r in rows], "cells": cells,
                      "packs": sorted(p.sha256 for _, packs in built for p in packs)}
            if not jobs.record_job_result(session, job, result):
                raise _Lost()  # rolls the rows back with it
    except _Lost:
        return False
    return True


class _Lost(Exception):
    pass


def _keep(blobs: BlobStore, upload: Path, sha256: str) -> None:
    """Copy the upload into the store as the demonstration file (the staged copy is removed when the job ends)."""
    target = blobs.path(DEMOS, sha256, ".hdf5")
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = target.with_suffix(f".{os.getpid()}.part")
        shutil.copyfile(upload, staging)
        os.replace(staging, target)


def discard_upload(blobs: BlobStore, job: jobs.Claimed) -> None:
    try:
        upload_path(blobs, job.payload.get("upload", "")).unlink(missing_ok=True)
    except Refused:
        pass


def _store(session: Session, task_id: str, demo, packs, file_sha256: str) -> Demonstration:
    existing = session.scalar(select(Demonstration).where(Demonstration.file_sha256 == file_sha256,
                                                          Demonstration.demo_key == demo.key))
    if existing is not None:
        return existing
    row = Demonstration(task_id=task_id, file_sha256=file_sha256, demo_key=demo.key, steps=demo.length,
                        has_images=bool(demo.images))
    session.add(row)
    for pack in packs:
        row.packs.append(Pack(sha256=pack.sha256, variant=pack.variant, builder=BUILDER_VERSION,
                              size=len(pack.archive)))
    return row
