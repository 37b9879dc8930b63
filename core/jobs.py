"""The job queue beside the episode queue: demonstration ingest and analysis runs, executed by workers.

The same rules as for episodes (core/queue.py): a claim leases a job and bumps its attempt, the attempt
is the fencing token of every write that ends it, a result is written once, and a lease that is not
renewed expires and the job is retried, up to max_attempts. A job can also fail on its own account (a
file that is not a usable demonstration file): then at once, with the reason, and it is not retried.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from datetime import timedelta

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session, aliased, sessionmaker

from core.database import transaction, utcnow
from core.models.jobs import Job, JobKind, JobState


@dataclass(frozen=True)
class Claimed:
    id: int
    kind: str
    attempt: int
    owner: str
    requires: str | None
    payload: dict
    created_by_key_id: int | None
    cell_id: str | None
    task_id: str | None
    worker: dict = field(default_factory=dict)  # who ran it and what it declared: recorded with the result


def enqueue(session: Session, kind: str, payload: dict, *, requires: str | None = None, key_id: int | None = None,
            cell_id: str | None = None, task_id: str | None = None) -> Job:
    """Add a job in the caller's transaction (it is claimable once that commits)."""
    if kind not in JobKind.ALL:
        raise ValueError(f"unknown job kind {kind!r}")
    job = Job(kind=kind, state=JobState.QUEUED, attempt=0, requires=requires, payload=payload, infra_errors=[],
              created_by_key_id=key_id, cell_id=cell_id, task_id=task_id, created_at=utcnow())
    session.add(job)
    session.flush()
    return job


def claim_job(factory: sessionmaker[Session], owner: str, lease_seconds: float,
              backends: Collection[str] | None = None, kinds: Collection[str] | None = None,
              readable: Collection[str] = ()) -> Claimed | None:
    """Lease the oldest queued job this worker can run: with `backends`, one that requires none or one
    of them; with `kinds`, only of those kinds. `backends` may map each name to the versions of what
    changes its results (a worker's declared capabilities): they are recorded with the job's result.
    `readable`: backends whose demonstration files this worker can distill without running the backend
    (an ingest job only reads its file: a rig's recording needs the rig's descriptor, not the rig)."""
    now = utcnow()
    with transaction(factory) as session:
        runnable = select(Job.id).where(Job.state == JobState.QUEUED)
        if backends is not None:
            runnable = runnable.where(or_(Job.requires.is_(None), Job.requires.in_(list(backends)),
                                          and_(Job.kind == JobKind.INGEST, Job.requires.in_(list(readable)))))
        if kinds is not None:
            runnable = runnable.where(Job.kind.in_(list(kinds)))
        runnable = runnable.where(or_(Job.kind != JobKind.RECORD, ~_recording_on(Job.requires)))
        next_queued = runnable.order_by(Job.id).limit(1).with_for_update(skip_locked=True).scalar_subquery()
        row = session.execute(
            update(Job)
            .where(Job.id == next_queued, Job.state == JobState.QUEUED)
            .values(state=JobState.LEASED, attempt=Job.attempt + 1, lease_owner=owner,
                    lease_expires_at=now + timedelta(seconds=lease_seconds), started_at=now)
            .returning(Job.id, Job.attempt)
        ).first()
        if row is None:
            return None
        job = session.get(Job, row.id)
        session.refresh(job)
        return Claimed(id=job.id, kind=job.kind, attempt=row.attempt, owner=owner, requires=job.requires,
                       payload=dict(job.payload or {}), created_by_key_id=job.created_by_key_id,
                       cell_id=job.cell_id, task_id=job.task_id, worker=_declared(owner, backends))


def _recording_on(backend):
    """Whether a record job for this backend is under way. Recording a task's demonstrations takes minutes
    (a fresh deployment queues one per built-in task), so one worker per backend records at a time and the
    others stay free for episodes and the other jobs."""
    recording = aliased(Job)
    return select(recording.id).where(recording.kind == JobKind.RECORD, recording.state == JobState.LEASED,
                                      recording.requires == backend).exists()


def _declared(owner: str, backends: Collection[str] | None) -> dict:
    if isinstance(backends, Mapping):
        return {"name": owner, "backends": {name: dict(versions) for name, versions in backends.items()}}
    return {"name": owner, "backends": sorted(backends) if backends is not None else None}


def _held(job: Claimed):
    return (Job.id == job.id, Job.attempt == job.attempt, Job.state == JobState.LEASED)


def holds(session: Session, job: Claimed) -> bool:
    """Whether this attempt still holds the job, locking its row until the caller's transaction ends
    (a worker writes the job's rows and its result in one transaction under this lock)."""
    return session.execute(select(Job.id).where(*_held(job)).with_for_update()).first() is not None


def renew(factory: sessionmaker[Session], job: Claimed, lease_seconds: float) -> bool:
    """Extend the lease; False means it was lost (expired and taken over)."""
    with transaction(factory) as session:
        return session.execute(update(Job).where(*_held(job)).values(
            lease_expires_at=utcnow() + timedelta(seconds=lease_seconds))).rowcount == 1


def record_job_result(factory_or_session, job: Claimed, result: dict) -> bool:
    """Write the job's result once; False if this attempt no longer holds the lease. Given a session,
    it writes in that session's transaction (with the rows the job made)."""
    if isinstance(factory_or_session, Session):
        return _record(factory_or_session, job, result)
    with transaction(factory_or_session) as session:
        return _record(session, job, result)


def _record(session: Session, job: Claimed, result: dict) -> bool:
    return session.execute(update(Job).where(*_held(job)).values(
        state=JobState.DONE, result={**result, "worker": job.worker}, error=None, lease_owner=None, lease_expires_at=None,
        finished_at=utcnow())).rowcount == 1


def fail(factory: sessionmaker[Session], job: Claimed, error: str, *, retry: bool = False,
         max_attempts: int = 3) -> bool:
    """End this attempt in failure. The job's own fault (`retry` False): failed at once, with `error`
    as its message. An infrastructure failure (`retry` True): queued again, or failed after max_attempts."""
    with transaction(factory) as session:
        return _fail_attempt(session, job.id, job.attempt, error, max_attempts if retry else 1,
                             prefix=f"{job.owner}: " if retry else "")


def release(factory: sessionmaker[Session], job: Claimed) -> None:
    """Give a job back untouched (the worker is shutting down)."""
    with transaction(factory) as session:
        session.execute(update(Job).where(*_held(job)).values(state=JobState.QUEUED, lease_owner=None,
                                                             lease_expires_at=None))


def reap(factory: sessionmaker[Session], max_attempts: int) -> int:
    """Requeue (or fail) jobs whose worker stopped renewing its lease. Returns how many."""
    now = utcnow()
    with transaction(factory) as session:
        expired = session.execute(
            select(Job.id, Job.attempt, Job.lease_owner)
            .where(Job.state == JobState.LEASED, Job.lease_expires_at < now)
            .with_for_update(skip_locked=True)
        ).all()
        return sum(_fail_attempt(session, row.id, row.attempt, f"{row.lease_owner}: lease expired (worker lost)",
                                 max_attempts) for row in expired)


def _fail_attempt(session: Session, job_id: int, attempt: int, error: str, max_attempts: int,
                  prefix: str = "") -> bool:
    job = session.get(Job, job_id, with_for_update=True)
    if job is None or job.attempt != attempt or job.state != JobState.LEASED:
        return False
    errors = [*(job.infra_errors or []), {"attempt": attempt, "error": (prefix + error)[-4000:],
                                          "at": utcnow().isoformat()}]
    values = {"infra_errors": errors, "lease_owner": None, "lease_expires_at": None}
    if len(errors) >= max_attempts:
        values |= {"state": JobState.FAILED, "error": error[-4000:], "finished_at": utcnow()}
    else:
        values |= {"state": JobState.QUEUED}
    return session.execute(update(Job).where(Job.id == job_id, Job.attempt == attempt,
                                             Job.state == JobState.LEASED).values(**values)).rowcount == 1
