"""What the workers and the queue are doing, for the dashboard's admin pages. Reads only: the
queue module (runs/queue.py) is what writes."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import and_, func, or_, select
from sqlalchemy.orm import Session

from server.runs.models import Episode, EpisodeState, Run, Worker


@dataclass
class Leased:
    episode: Episode
    run: Run


def workers(session: Session) -> list[tuple[Worker, Episode | None, Run | None]]:
    rows = session.execute(
        select(Worker, Episode, Run)
        .outerjoin(Episode, Worker.episode_id == Episode.id)
        .outerjoin(Run, Episode.run_id == Run.id)
        .order_by(Worker.id)
    ).all()
    return [(w, e, r) for w, e, r in rows]


def queue_counts(session: Session) -> dict[str, dict[str, int]]:
    """Episodes by run kind and state."""
    counts: dict[str, dict[str, int]] = {}
    for kind, state, n in session.execute(
        select(Run.kind, Episode.state, func.count()).join(Run, Episode.run_id == Run.id).group_by(Run.kind, Episode.state)
    ):
        counts.setdefault(kind, {})[state] = n
    return counts


def leased(session: Session, limit: int = 200) -> list[Leased]:
    rows = session.execute(
        select(Episode, Run).join(Run, Episode.run_id == Run.id)
        .where(Episode.state == EpisodeState.LEASED).order_by(Episode.lease_expires_at).limit(limit)
    ).all()
    return [Leased(e, r) for e, r in rows]


def with_infrastructure_errors(session: Session, limit: int = 200) -> list[Leased]:
    """Episodes with at least one infrastructure failure, newest first. An attempt that failed for the
    worker's sake requeues the episode (a later claim bumps its attempt) or fails it."""
    rows = session.execute(
        select(Episode, Run).join(Run, Episode.run_id == Run.id)
        .where(or_(Episode.state == EpisodeState.FAILED, Episode.attempt > 1,
                   and_(Episode.state == EpisodeState.QUEUED, Episode.attempt >= 1)))
        .order_by(Episode.id.desc()).limit(limit * 4)
    ).all()
    return [Leased(e, r) for e, r in rows if e.infra_errors][:limit]
