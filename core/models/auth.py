from __future__ import annotations

from datetime import datetime

from sqlalchemy import Column, ForeignKey, String, Table
from sqlalchemy.orm import Mapped, mapped_column, relationship

from core.database import Base, UTCDateTime, utcnow

api_key_cells = Table(
    "api_key_cells",
    Base.metadata,
    Column("key_id", ForeignKey("api_keys.id", ondelete="CASCADE"), primary_key=True),
    Column("cell_id", ForeignKey("cells.id", ondelete="CASCADE"), primary_key=True),
)


class ApiKey(Base):
    """An API key. Only a SHA-256 of the secret is stored; the prefix identifies the key in logs."""

    __tablename__ = "api_keys"

    id: Mapped[int] = mapped_column(primary_key=True)
    prefix: Mapped[str] = mapped_column(String(16), unique=True)
    secret_sha256: Mapped[str] = mapped_column(String(64))
    role: Mapped[str] = mapped_column(String(16))  # admin | agent
    name: Mapped[str] = mapped_column(String(200), default="")
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(UTCDateTime)

    cells: Mapped[list["Cell"]] = relationship(secondary=api_key_cells, lazy="selectin")  # noqa: F821

    @property
    def cell_ids(self) -> list[str]:
        return sorted(c.id for c in self.cells)
