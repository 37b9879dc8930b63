"""The episode queue in the database: claim with a lease, renew, record exactly once, reap.

Every write that ends an attempt is conditional on (episode id, attempt, state = leased): the attempt
number is a fencing token, so a worker that lost its lease cannot overwrite the result of the one that
took the episode over. PostgreSQL claimers skip each other's locked rows; SQLite serializes writers.
"""

from __future__ import annotations

import socket
from collections.abc import Collection
from dataclasses import dataclass
from datetime import timedelta

from sqlalchemy import bindparam, func, select, update
from sqlalchemy.orm import Session, sessionmaker

from core.models.catalog import Cell, Suite, Task
from core.database import transaction, utcnow
from core.packs import packs_ready
from core.models.programs import ProgramVersion
from core.models.runs import Episode, EpisodeState, Run, Worker

RESULT_FIELDS = (
    "success", "exit_reason", "steps", "sim_time", "wall_time", "calls", "error", "output", "trace", "environment",
    "timing",
)
OPTIONAL_RESULT_FIELDS = ("video",)  # absent from results of workers that record no video


@dataclass(frozen=True)
class Job:
    episode_id: int
    attempt: int
    owner: str
    run_id: int
    cell_id: str
    kind: str  # dev | sealed
    seed: int
    backend: str
    env_name: str
    horizon: int
    cameras: list
    scene: dict
    objects: dict
    budgets: dict
    source: str
    sha256: str


# A sealed band goes ahead of development, but not forever: serving a sealed episode dates its cell this
# far back, so a development cell that has waited longer than this is served first.
SEALED_HEAD_START = timedelta(seconds=60)


def fair_share() -> tuple:
    """The claim's order between cells: round-robin, the cell served least recently first (a cell never
    served before first of all), so that one agent's runs cannot keep another's waiting; a sealed band's
    cell counts as served SEALED_HEAD_START earlier than it was, so a band released like a leaderboard
    result is not spread thin among many agents' development runs. Within a cell, episodes go by id (a
    sealed band's ids are in a secret random order)."""
    return (Cell.last_served_at.asc().nulls_first(),)


def _claim_statement(for_backends: bool):
    runnable = select(Episode.id).join(Run, Episode.run_id == Run.id).join(Cell, Run.cell_id == Cell.id)
    if for_backends:
        runnable = runnable.join(Task, Cell.task_id == Task.id).join(Suite, Task.suite_id == Suite.id) \
            .where(Suite.backend.in_(bindparam("backends", expanding=True)))
    next_queued = (
        runnable
        .where(Episode.state == EpisodeState.QUEUED, packs_ready())
        .order_by(*fair_share(), Episode.id)
        .limit(1)
        .with_for_update(of=Episode, skip_locked=True)
        .scalar_subquery()
    )
    return (
        _update(Episode)
        .where(Episode.id == next_queued, Episode.state == EpisodeState.QUEUED)
        .values(state=EpisodeState.LEASED, attempt=Episode.attempt + 1, lease_owner=bindparam("owner"),
                lease_expires_at=bindparam("expires"))
        .returning(Episode.id, Episode.attempt)
    )


def claim(factory: sessionmaker[Session], owner: str, lease_seconds: float,
          backends: Collection[str] | None = None) -> Job | None:
    """Lease the next episode; with `backends`, only one whose task runs on a backend this worker has
    (a worker environment declares what it can run: LIBERO's, say, beside robosuite 1.5's). A cell whose
    packs are still being built (core/packs.py packs_ready) waits: its episodes stay queued until then."""
    now = utcnow()
    lease = {"owner": owner, "expires": now + timedelta(seconds=lease_seconds)}
    with transaction(factory) as session:
        if backends is None:
            row = session.execute(_CLAIM, lease).first()
        else:
            row = session.execute(_CLAIM_FOR_BACKENDS, lease | {"backends": list(backends)}).first()
        if row is None:
            return None
        job = _job(session, row.id, row.attempt, owner)
        served_at = now - SEALED_HEAD_START if job.kind == "sealed" else now
        session.execute(_CELL_SERVED, {"cell_id": job.cell_id, "served_at": served_at})
        session.execute(_WORKER_ON, {"owner": owner, "worker_episode": row.id, "now": now})
        return job


def _job(session: Session, episode_id: int, attempt: int, owner: str) -> Job:
    row = session.execute(_JOB, {"episode_id": episode_id}).one()
    return Job(
        episode_id=episode_id, attempt=attempt, owner=owner, run_id=row.run_id, cell_id=row.cell_id, kind=row.kind,
        seed=row.seed, backend=row.backend, env_name=row.cell_env_name or row.env_name, horizon=row.horizon,
        cameras=list(row.cameras), scene=dict(row.scene), objects=dict(row.objects), budgets=dict(row.budgets),
        source=row.source, sha256=row.sha256,
    )


def _update(model):
    # For statements whose session holds no rows: nothing in it to synchronize (the ORM's default looks
    # through the session for every statement, a millisecond of a worker's time per episode).
    return update(model).execution_options(synchronize_session=False)


def _attempt(job: Job) -> dict:
    return {"held_id": job.episode_id, "held_attempt": job.attempt}


def renew(factory: sessionmaker[Session], job: Job, lease_seconds: float) -> bool:
    """Extend the lease; False means it was lost (expired and taken over)."""
    now = utcnow()
    with transaction(factory) as session:
        result = session.execute(_RENEW, _attempt(job) | {"expires": now + timedelta(seconds=lease_seconds)})
        session.execute(_HEARTBEAT, {"owner": job.owner, "now": now})
        return result.rowcount == 1


def record_result(factory: sessionmaker[Session], job: Job, result: dict) -> bool:
    """Write the episode's result once; False if this attempt no longer holds the lease."""
    values = {f"result_{name}": result[name] for name in RESULT_FIELDS} \
        | {f"result_{name}": result.get(name) for name in OPTIONAL_RESULT_FIELDS}
    with transaction(factory) as session:
        written = session.execute(_RECORD, _attempt(job) | values | {"now": utcnow()}).rowcount == 1
        if written:
            _finish_run_if_complete(session, job.run_id)
        _worker_idle(session, job.owner)
        return written


def record_video(factory: sessionmaker[Session], job: Job, sha256: str) -> bool:
    """Attach the episode's video, which the worker draws after recording the result (worker/video.py), to the
    result of this attempt; False if the episode holds another attempt's result by now."""
    with transaction(factory) as session:
        return session.execute(
            _update(Episode)
            .where(Episode.id == job.episode_id, Episode.attempt == job.attempt, Episode.state == EpisodeState.DONE)
            .values(video=sha256)
        ).rowcount == 1


def record_infra_failure(factory: sessionmaker[Session], job: Job, error: str, max_attempts: int) -> bool:
    """The worker, not the program, failed: requeue the episode, or fail it after max_attempts."""
    with transaction(factory) as session:
        written = _fail_attempt(session, job.episode_id, job.attempt, f"{job.owner}: {error}", max_attempts)
        _worker_idle(session, job.owner)
        return written


def release(factory: sessionmaker[Session], job: Job) -> None:
    """Give an episode back untouched (the worker is shutting down)."""
    with transaction(factory) as session:
        session.execute(_RELEASE, _attempt(job))
        _worker_idle(session, job.owner)


def reap_expired(factory: sessionmaker[Session], max_attempts: int) -> int:
    """Requeue (or fail) episodes whose worker stopped renewing its lease. Returns how many."""
    now = utcnow()
    with transaction(factory) as session:
        expired = session.execute(
            select(Episode.id, Episode.attempt, Episode.lease_owner)
            .where(Episode.state == EpisodeState.LEASED, Episode.lease_expires_at < now)
            .with_for_update(skip_locked=True)
        ).all()
        return sum(
            _fail_attempt(session, row.id, row.attempt, f"{row.lease_owner}: lease expired (worker lost)", max_attempts)
            for row in expired
        )


def _fail_attempt(session: Session, episode_id: int, attempt: int, error: str, max_attempts: int) -> bool:
    episode = session.get(Episode, episode_id, with_for_update=True)
    if episode is None or episode.attempt != attempt or episode.state != EpisodeState.LEASED:
        return False
    errors = [*episode.infra_errors, {"attempt": attempt, "error": error[-4000:], "at": utcnow().isoformat()}]
    values = {"infra_errors": errors, "lease_owner": None, "lease_expires_at": None}
    if len(errors) >= max_attempts:
        values |= {"state": EpisodeState.FAILED, "exit_reason": "infrastructure", "error": error[-4000:],
                   "success": None, "finished_at": utcnow()}
    else:
        values |= {"state": EpisodeState.QUEUED}
    written = session.execute(update(Episode).where(  # the session holds the episode: the ORM keeps it in step
        Episode.id == episode_id, Episode.attempt == attempt, Episode.state == EpisodeState.LEASED
    ).values(**values)).rowcount == 1
    if written and values["state"] == EpisodeState.FAILED:
        _finish_run_if_complete(session, episode.run_id)
    return written


def _finish_run_if_complete(session: Session, run_id: int) -> None:
    # Lock the run row so that two workers finishing its last two episodes cannot both miss the end.
    session.execute(_LOCK_RUN, {"run_id": run_id})
    if session.scalar(_UNFINISHED, {"run_id": run_id}) == 0:
        session.execute(_RUN_FINISHED, {"run_id": run_id, "now": utcnow()})


def register_worker(factory: sessionmaker[Session], owner: str, pid: int, info: dict) -> None:
    with transaction(factory) as session:
        worker = session.get(Worker, owner) or Worker(id=owner)  # a restarted local worker keeps its name
        worker.host, worker.pid, worker.started_at = socket.gethostname(), pid, utcnow()
        worker.info, worker.heartbeat_at, worker.episode_id = info, utcnow(), None
        session.add(worker)


def heartbeat(factory: sessionmaker[Session], owner: str) -> None:
    with transaction(factory) as session:
        session.execute(_HEARTBEAT, {"owner": owner, "now": utcnow()})


def _worker_idle(session: Session, owner: str) -> None:
    session.execute(_WORKER_ON, {"owner": owner, "worker_episode": None, "now": utcnow()})


# The statements of a worker's every episode, built once: building one (and its cache key) took longer
# than running it on SQLite. Values come as bound parameters.
_CLAIM, _CLAIM_FOR_BACKENDS = _claim_statement(False), _claim_statement(True)
_JOB = (  # the episode's seed and what its run, version, cell and task say, as columns (no rows to track)
    select(Episode.seed, Run.id.label("run_id"), Run.kind, ProgramVersion.source, ProgramVersion.sha256,
           Cell.id.label("cell_id"), Cell.env_name.label("cell_env_name"), Cell.scene, Cell.budgets,
           Task.env_name, Task.horizon, Task.cameras, Task.objects, Suite.backend)
    .join(Run, Episode.run_id == Run.id)
    .join(ProgramVersion, Run.version_id == ProgramVersion.id)
    .join(Cell, Run.cell_id == Cell.id)
    .join(Task, Cell.task_id == Task.id)
    .join(Suite, Task.suite_id == Suite.id)
    .where(Episode.id == bindparam("episode_id"))
)
_HELD = (Episode.id == bindparam("held_id"), Episode.attempt == bindparam("held_attempt"),
         Episode.state == EpisodeState.LEASED)
_RENEW = _update(Episode).where(*_HELD).values(lease_expires_at=bindparam("expires"))
_RELEASE = _update(Episode).where(*_HELD).values(state=EpisodeState.QUEUED, lease_owner=None, lease_expires_at=None)
_RECORD = _update(Episode).where(*_HELD).values(
    **{name: bindparam(f"result_{name}") for name in (*RESULT_FIELDS, *OPTIONAL_RESULT_FIELDS)},
    state=EpisodeState.DONE, lease_owner=None, lease_expires_at=None, finished_at=bindparam("now"))
_CELL_SERVED = _update(Cell).where(Cell.id == bindparam("cell_id")).values(last_served_at=bindparam("served_at"))
_WORKER_ON = _update(Worker).where(Worker.id == bindparam("owner")).values(
    episode_id=bindparam("worker_episode"), heartbeat_at=bindparam("now"))
_HEARTBEAT = _update(Worker).where(Worker.id == bindparam("owner")).values(heartbeat_at=bindparam("now"))
_LOCK_RUN = select(Run.id).where(Run.id == bindparam("run_id")).with_for_update()
_UNFINISHED = select(func.count()).select_from(Episode).where(
    Episode.run_id == bindparam("run_id"), Episode.state.not_in(EpisodeState.FINISHED))
_RUN_FINISHED = _update(Run).where(Run.id == bindparam("run_id"), Run.finished_at.is_(None)) \
    .values(finished_at=bindparam("now"))
