from __future__ import annotations

from datetime import datetime

from sqlalchemy import ForeignKey, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from core.database import Base, UTCDateTime, utcnow


class TrialState:
    WAITING = "waiting"  # for the operator to arrange the scene and confirm
    CONFIRMED = "confirmed"  # arranged: its episode is queued, runs, then waits for the judge
    JUDGED = "judged"


class Trial(Base):
    """One trial of a human-judged sealed band (a rig cell's): the operator confirms its scene is arranged,
    the episode runs, then a judge key marks it. Its number is the episode's seed."""

    __tablename__ = "trials"
    __table_args__ = (UniqueConstraint("run_id", "number"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    number: Mapped[int]
    state: Mapped[str] = mapped_column(String(16), default=TrialState.WAITING)
    confirmed_by_key_id: Mapped[int | None] = mapped_column(ForeignKey("api_keys.id", ondelete="SET NULL"))
    confirmed_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    judge_key_id: Mapped[int | None] = mapped_column(ForeignKey("api_keys.id", ondelete="SET NULL"))
    judged_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    success: Mapped[bool | None]
    note: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
