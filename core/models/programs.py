from __future__ import annotations

from datetime import datetime

from sqlalchemy import ForeignKey, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from core.database import Base, JSONDoc, UTCDateTime, utcnow


class ProgramVersion(Base):
    """One submitted policy program: its exact source, hash, per-cell number and static-check verdict."""

    __tablename__ = "program_versions"
    __table_args__ = (
        UniqueConstraint("cell_id", "number"),
        UniqueConstraint("cell_id", "sha256"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    cell_id: Mapped[str] = mapped_column(ForeignKey("cells.id"), index=True)
    number: Mapped[int]
    sha256: Mapped[str] = mapped_column(String(64))
    source: Mapped[str] = mapped_column(Text)
    size: Mapped[int]
    check: Mapped[dict] = mapped_column(JSONDoc)
    author_key_id: Mapped[int | None] = mapped_column(ForeignKey("api_keys.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
