from __future__ import annotations

from datetime import datetime

from sqlalchemy import Column, ForeignKey, Integer, String, Table, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from core.database import Base, UTCDateTime, utcnow

cell_packs = Table(
    "cell_packs",
    Base.metadata,
    Column("cell_id", ForeignKey("cells.id", ondelete="CASCADE"), primary_key=True),
    Column("pack_id", ForeignKey("packs.id", ondelete="CASCADE"), primary_key=True),
    Column("position", Integer, nullable=False),
)


class Demonstration(Base):
    """One recorded episode of a task, inside an uploaded HDF5 file (stored content-addressed)."""

    __tablename__ = "demonstrations"
    __table_args__ = (UniqueConstraint("file_sha256", "demo_key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    task_id: Mapped[str] = mapped_column(ForeignKey("tasks.id"), index=True)
    file_sha256: Mapped[str] = mapped_column(String(64))
    demo_key: Mapped[str] = mapped_column(String(64))
    steps: Mapped[int]
    has_images: Mapped[bool]
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    packs: Mapped[list["Pack"]] = relationship(back_populates="demonstration", lazy="selectin")


class Pack(Base):
    """The distilled evidence of one demonstration, in one variant; its bytes are content-addressed."""

    __tablename__ = "packs"
    __table_args__ = (UniqueConstraint("demonstration_id", "variant", "builder"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    demonstration_id: Mapped[int] = mapped_column(ForeignKey("demonstrations.id", ondelete="CASCADE"))
    variant: Mapped[str] = mapped_column(String(16))  # full | images | raw
    builder: Mapped[str] = mapped_column(String(64))
    size: Mapped[int]
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    demonstration: Mapped[Demonstration] = relationship(back_populates="packs", lazy="joined")
