from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel

from server.packs.schemas import AnalysisOut, IngestOut


class StartFramesOut(BaseModel):
    rendered: list[str]  # the start frames' file names, <task>.<axis>.<key>.png


class JobOut(BaseModel):
    """Work a worker does for a request (a demonstration upload, an analysis run): poll GET /jobs/{id}
    until `state` is done (then `result`) or failed (then `error`)."""

    id: int
    kind: str  # ingest | analysis | record (a built-in task's demonstrations, recorded then ingested) | start_frames
    state: str  # queued | leased | done | failed
    attempt: int
    task: str | None
    cell: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    error: str | None
    result: IngestOut | AnalysisOut | StartFramesOut | None
    worker: dict | None = None  # admins: the worker that ran it, its name and the backends (with versions) it declared
