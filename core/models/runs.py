from __future__ import annotations

from datetime import datetime

from sqlalchemy import ForeignKey, Index, String, Text, UniqueConstraint, text
from sqlalchemy.orm import Mapped, mapped_column, relationship

from core.database import Base, JSONDoc, UTCDateTime, utcnow


class EpisodeState:
    QUEUED = "queued"
    LEASED = "leased"
    HELD = "held"  # a human-judged trial waiting for its operator: no worker claims it (server/trials/)
    DONE = "done"  # the program ran; its result is recorded (success or not)
    FAILED = "failed"  # infrastructure failure after the allowed attempts

    FINISHED = (DONE, FAILED)


ONE_SEALED_RUN_PER_CELL = "uq_runs_one_sealed_per_cell"


class Run(Base):
    """A program version on a set of seeds of one band of its cell."""

    __tablename__ = "runs"
    __table_args__ = (
        # A cell is evaluated once: the database refuses a second sealed run, however the requests race.
        Index(ONE_SEALED_RUN_PER_CELL, "cell_id", unique=True,
              sqlite_where=text("kind = 'sealed'"), postgresql_where=text("kind = 'sealed'")),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    cell_id: Mapped[str] = mapped_column(ForeignKey("cells.id"), index=True)
    version_id: Mapped[int] = mapped_column(ForeignKey("program_versions.id"), index=True)
    kind: Mapped[str] = mapped_column(String(16))  # dev | sealed
    seeds: Mapped[list] = mapped_column(JSONDoc)
    created_by_key_id: Mapped[int | None] = mapped_column(ForeignKey("api_keys.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    judged_at: Mapped[datetime | None] = mapped_column(UTCDateTime)  # a human-judged band's last judgment

    episodes: Mapped[list["Episode"]] = relationship(
        back_populates="run", order_by="Episode.seed", lazy="selectin"
    )
    cell: Mapped["Cell"] = relationship()  # noqa: F821  (whose development feedback decides what agents see)
    version: Mapped["ProgramVersion"] = relationship()  # noqa: F821


class Episode(Base):
    """One seed of a run. State machine: queued -> leased -> done | failed; the result is written once."""

    __tablename__ = "episodes"
    __table_args__ = (
        UniqueConstraint("run_id", "seed"),
        Index("ix_episodes_claim", "state", "id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    seed: Mapped[int]
    state: Mapped[str] = mapped_column(String(16), default=EpisodeState.QUEUED)
    attempt: Mapped[int] = mapped_column(default=0)  # fencing token: bumped on every lease
    lease_owner: Mapped[str | None] = mapped_column(String(128))
    lease_expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    infra_errors: Mapped[list] = mapped_column(JSONDoc, default=list)

    # The result, written exactly once by the attempt that holds the lease.
    success: Mapped[bool | None]
    exit_reason: Mapped[str | None] = mapped_column(String(64))
    steps: Mapped[int | None]
    sim_time: Mapped[float | None]
    wall_time: Mapped[float | None]
    calls: Mapped[dict | None] = mapped_column(JSONDoc)
    error: Mapped[str | None] = mapped_column(Text)
    output: Mapped[str | None] = mapped_column(Text)
    trace: Mapped[list | None] = mapped_column(JSONDoc)
    environment: Mapped[dict | None] = mapped_column(JSONDoc)  # simulator versions and jail profile
    timing: Mapped[dict | None] = mapped_column(JSONDoc)  # seconds: setup, physics, rendering, program, harness
    video: Mapped[str | None] = mapped_column(String(64))  # sha256 of the scene camera's recording (blob "videos")
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime)

    run: Mapped[Run] = relationship(back_populates="episodes")


class Worker(Base):
    """A worker process, as it last reported itself."""

    __tablename__ = "workers"

    id: Mapped[str] = mapped_column(String(128), primary_key=True)
    host: Mapped[str] = mapped_column(String(255))
    pid: Mapped[int]
    started_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    heartbeat_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    episode_id: Mapped[int | None] = mapped_column(ForeignKey("episodes.id", ondelete="SET NULL"))
    info: Mapped[dict] = mapped_column(JSONDoc, default=dict)
