from __future__ import annotations

from datetime import datetime

from sqlalchemy import ForeignKey, Index, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from core.database import Base, JSONDoc, UTCDateTime, utcnow


class JobState:
    QUEUED = "queued"
    LEASED = "leased"
    DONE = "done"
    FAILED = "failed"  # the job's own fault (a bad file), or infrastructure after the allowed attempts

    FINISHED = (DONE, FAILED)
    PENDING = (QUEUED, LEASED)


class JobKind:
    INGEST = "ingest"  # an uploaded demonstration file -> demonstrations -> packs
    ANALYSIS = "analysis"  # an agent's analysis code on its cell's packs
    RECORD = "record"  # a built-in task's scripted demonstrations recorded, then ingested (a fresh deployment's)
    START_FRAMES = "start_frames"  # a task's start frame per axis, rendered for the dashboard

    ALL = (INGEST, ANALYSIS, RECORD, START_FRAMES)


class Job(Base):
    """Work besides episodes that a worker runs, under a lease, its result written once (the attempt
    number is the fencing token, as for episodes). State machine: queued -> leased -> done | failed."""

    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_claim", "state", "id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))
    state: Mapped[str] = mapped_column(String(16), default=JobState.QUEUED)
    attempt: Mapped[int] = mapped_column(default=0)
    lease_owner: Mapped[str | None] = mapped_column(String(128))
    lease_expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    requires: Mapped[str | None] = mapped_column(String(64))  # a backend the worker must have, or none
    payload: Mapped[dict] = mapped_column(JSONDoc, default=dict)
    result: Mapped[dict | None] = mapped_column(JSONDoc)
    error: Mapped[str | None] = mapped_column(Text)
    infra_errors: Mapped[list] = mapped_column(JSONDoc, default=list)
    created_by_key_id: Mapped[int | None] = mapped_column(ForeignKey("api_keys.id", ondelete="SET NULL"))
    cell_id: Mapped[str | None] = mapped_column(ForeignKey("cells.id"))
    task_id: Mapped[str | None] = mapped_column(ForeignKey("tasks.id"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
