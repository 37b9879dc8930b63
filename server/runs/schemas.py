"""Run and episode views. A sealed run shows no per-episode outcome until its whole band is done."""

from __future__ import annotations

from collections import Counter
from datetime import datetime

from pydantic import BaseModel, Field

from server.runs.models import Episode, EpisodeState, Run


class RunIn(BaseModel):
    seeds: str | list[int] | None = Field(
        default=None, description="seeds of the development band, as a list or like '51-55,60'; default: all"
    )


class EpisodeOut(BaseModel):
    id: int
    seed: int
    state: str
    attempt: int
    success: bool | None = None
    exit_reason: str | None = None
    steps: int | None = None
    sim_time: float | None = None
    wall_time: float | None = None
    calls: dict | None = None
    error: str | None = None
    infra_errors: int = 0

    @classmethod
    def of(cls, e: Episode) -> "EpisodeOut":
        return cls(id=e.id, seed=e.seed, state=e.state, attempt=e.attempt, success=e.success,
                   exit_reason=e.exit_reason, steps=e.steps, sim_time=e.sim_time, wall_time=e.wall_time,
                   calls=e.calls, error=e.error, infra_errors=len(e.infra_errors or []))


class EpisodeDetail(EpisodeOut):
    run: int
    output: str | None = None
    trace: list | None = None
    environment: dict | None = None
    timing: dict | None = None
    video: str | None = Field(default=None, description="sha256 of the episode's video (WebM) from a scene camera")
    finished_at: datetime | None = None

    @classmethod
    def of(cls, e: Episode) -> "EpisodeDetail":
        return cls(**EpisodeOut.of(e).model_dump(), run=e.run_id, output=e.output, trace=e.trace,
                   environment=e.environment, timing=e.timing, video=e.video, finished_at=e.finished_at)


class RunOut(BaseModel):
    id: int
    cell: str
    version: int
    kind: str
    seeds: list[int]
    state: str  # queued | running | done
    counts: dict[str, int]
    finished: int
    total: int
    successes: int | None
    created_at: datetime
    finished_at: datetime | None
    episodes: list[EpisodeOut] | None

    @classmethod
    def of(cls, run: Run) -> "RunOut":
        counts = Counter(e.state for e in run.episodes)
        finished = sum(counts[s] for s in EpisodeState.FINISHED)
        released = run.kind != "sealed" or run.finished_at is not None
        if run.finished_at is not None:
            state = "done"
        elif counts[EpisodeState.QUEUED] == len(run.episodes):
            state = "queued"
        else:
            state = "running"
        return cls(
            id=run.id, cell=run.cell_id, version=run.version_id, kind=run.kind, seeds=run.seeds, state=state,
            counts=dict(counts) if released else {"finished": finished, "total": len(run.episodes)},
            finished=finished, total=len(run.episodes),
            successes=sum(bool(e.success) for e in run.episodes) if released else None,
            created_at=run.created_at, finished_at=run.finished_at,
            episodes=[EpisodeOut.of(e) for e in run.episodes] if released else None,
        )
