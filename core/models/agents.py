from __future__ import annotations

from datetime import datetime

from sqlalchemy import ForeignKey, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from core.database import Base, JSONDoc, UTCDateTime, utcnow


class AgentSession(Base):
    """One fresh coding agent developing one cell: its limits, transcript, tokens and cost."""

    __tablename__ = "agent_sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    cell_id: Mapped[str] = mapped_column(ForeignKey("cells.id"), index=True)
    model: Mapped[str] = mapped_column(String(128))
    limits: Mapped[dict] = mapped_column(JSONDoc)
    state: Mapped[str] = mapped_column(String(16), default="queued")  # queued | running | done | failed | stopped
    attempt: Mapped[int] = mapped_column(default=0)
    lease_owner: Mapped[str | None] = mapped_column(String(128))
    lease_expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    stop_requested: Mapped[bool] = mapped_column(default=False)
    stop_reason: Mapped[str | None] = mapped_column(String(64))
    error: Mapped[str | None] = mapped_column(Text)

    turns: Mapped[int] = mapped_column(default=0)
    tool_calls: Mapped[int] = mapped_column(default=0)
    input_tokens: Mapped[int] = mapped_column(default=0)
    output_tokens: Mapped[int] = mapped_column(default=0)
    cache_read_tokens: Mapped[int] = mapped_column(default=0)
    cost_usd: Mapped[float | None]
    versions_submitted: Mapped[int] = mapped_column(default=0)
    dev_episodes: Mapped[int] = mapped_column(default=0)
    frozen_version_id: Mapped[int | None] = mapped_column(ForeignKey("program_versions.id", ondelete="SET NULL"))
    transcript: Mapped[list] = mapped_column(JSONDoc, default=list)  # messages; images as blob references

    created_by_key_id: Mapped[int | None] = mapped_column(ForeignKey("api_keys.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime)

    @property
    def hours(self) -> float | None:
        if self.started_at is None:
            return None
        return ((self.finished_at or utcnow()) - self.started_at).total_seconds() / 3600
