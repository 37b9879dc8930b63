"""What the workers and the queue are doing, for the dashboard's admin pages. Reads only: the
queue module (runs/queue.py) is what writes.

Admins included, nobody learns from here where a sealed band is until it is released: not which seed a
worker runs, nor when a lease began or ends, nor how many attempts failed (a requeue would show as an
episode going back to queued). Such a band appears only as its run, with how many episodes finished."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import and_, func, or_, select
from sqlalchemy.orm import Session

from core.models.runs import Episode, EpisodeState, Run, Worker


@dataclass
class Leased:
    episode: Episode
    run: Run


def sealed(run: Run | None) -> bool:
    """A sealed band not yet released: none of its episodes may be told apart."""
    return run is not None and run.kind == "sealed" and run.finished_at is None


def _unsealed():
    return or_(Run.kind != "sealed", Run.finished_at.is_not(None))


def workers(session: Session) -> list[tuple[Worker, Episode | None, Run | None]]:
    """Each worker with what it runs; within a sealed band, only the run (the episode is None)."""
    rows = session.execute(
        select(Worker, Episode, Run)
        .outerjoin(Episode, Worker.episode_id == Episode.id)
        .outerjoin(Run, Episode.run_id == Run.id)
        .order_by(Worker.id)
    ).all()
    return [(w, None if sealed(r) else e, r) for w, e, r in rows]


def queue_counts(session: Session) -> dict[str, dict[str, int]]:
    """Episodes by run kind and state. Sealed runs count only "finished" and "unfinished" episodes."""
    counts: dict[str, dict[str, int]] = {}
    for kind, state, n in session.execute(
        select(Run.kind, Episode.state, func.count()).join(Run, Episode.run_id == Run.id).group_by(Run.kind, Episode.state)
    ):
        if kind == "sealed":
            state = "finished" if state in EpisodeState.FINISHED else "unfinished"
        by_state = counts.setdefault(kind, {})
        by_state[state] = by_state.get(state, 0) + n
    return counts


def leased(session: Session, limit: int = 200) -> list[Leased]:
    """Leased episodes, soonest expiry first, but none of a sealed band (see sealed_leases)."""
    rows = session.execute(
        select(Episode, Run).join(Run, Episode.run_id == Run.id)
        .where(Episode.state == EpisodeState.LEASED, _unsealed()).order_by(Episode.lease_expires_at).limit(limit)
    ).all()
    return [Leased(e, r) for e, r in rows]


def sealed_leases(session: Session) -> dict[int, int]:
    """Sealed run id -> how many of its episodes are leased now (which, by whom and until when is hidden)."""
    return dict(session.execute(
        select(Run.id, func.count()).join(Episode, Episode.run_id == Run.id)
        .where(Episode.state == EpisodeState.LEASED, Run.kind == "sealed", Run.finished_at.is_(None))
        .group_by(Run.id)
    ).all())


def with_infrastructure_errors(session: Session, limit: int = 200) -> list[Leased]:
    """Episodes with at least one infrastructure failure, newest first, none of a sealed band until it is
    released. An attempt that failed for the worker's sake requeues the episode (a later claim bumps its
    attempt) or fails it."""
    rows = session.execute(
        select(Episode, Run).join(Run, Episode.run_id == Run.id)
        .where(or_(Episode.state == EpisodeState.FAILED, Episode.attempt > 1,
                   and_(Episode.state == EpisodeState.QUEUED, Episode.attempt >= 1)), _unsealed())
        .order_by(Episode.id.desc()).limit(limit * 4)
    ).all()
    return [Leased(e, r) for e, r in rows if e.infra_errors][:limit]
