from __future__ import annotations

from datetime import datetime

from sqlalchemy import ForeignKey, String, Text, false as sa_false
from sqlalchemy.orm import Mapped, mapped_column, relationship

from core.database import Base, JSONDoc, UTCDateTime, utcnow


class Suite(Base):
    """A benchmark family on one simulator backend (e.g. Meta-World)."""

    __tablename__ = "suites"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    backend: Mapped[str] = mapped_column(String(32))
    description: Mapped[str] = mapped_column(Text, default="")


class Task(Base):
    """One task of a suite: the scene, its intent sentence, horizon and the simulator's own predicate."""

    __tablename__ = "tasks"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    suite_id: Mapped[str] = mapped_column(ForeignKey("suites.id"))
    env_name: Mapped[str] = mapped_column(String(128))
    intent: Mapped[str] = mapped_column(Text)
    horizon: Mapped[int]  # simulation (control) steps
    cameras: Mapped[list] = mapped_column(JSONDoc)
    notes: Mapped[str] = mapped_column(Text, default="")  # backend facts every brief states
    objects: Mapped[dict] = mapped_column(JSONDoc, default=dict)  # prompt phrase -> scene names (oracle)
    # Who decides an episode's success: the benchmark's predicate, or a person (the rig: server/trials/).
    judge: Mapped[str] = mapped_column(String(16), default="predicate", server_default="predicate")

    suite: Mapped[Suite] = relationship(lazy="joined")


class Cell(Base):
    """The unit of an experiment: task x perturbation axis x arm, with its bands and budgets."""

    __tablename__ = "cells"

    id: Mapped[str] = mapped_column(String(96), primary_key=True)
    task_id: Mapped[str] = mapped_column(ForeignKey("tasks.id"))
    axis: Mapped[str] = mapped_column(String(16))  # stock | pos | task
    arm: Mapped[str] = mapped_column(String(16))  # k0 | k1 | k3 | images | raw
    intent: Mapped[str] = mapped_column(Text)  # the sentence this cell's agent is given
    scene: Mapped[dict] = mapped_column(JSONDoc, default=dict)  # backend overrides for the axis
    env_name: Mapped[str | None] = mapped_column(String(128))  # the rewarded task, where the axis changes it
    demo_tasks: Mapped[list] = mapped_column(JSONDoc, default=list)  # tasks whose demonstrations it gets
    dev_seed_lo: Mapped[int]
    dev_seed_hi: Mapped[int]
    sealed_seed_lo: Mapped[int]
    sealed_seed_hi: Mapped[int]
    budgets: Mapped[dict] = mapped_column(JSONDoc)
    # Development, bounded per cell (server/catalog/development.py): episodes and versions in all, and
    # whether its agents are told the benchmark's success predicate for development episodes (ablations).
    dev_episode_budget: Mapped[int] = mapped_column(default=100, server_default="100")
    dev_version_budget: Mapped[int] = mapped_column(default=20, server_default="20")
    dev_feedback: Mapped[bool] = mapped_column(default=False, server_default=sa_false())
    last_served_at: Mapped[datetime | None] = mapped_column(UTCDateTime)  # the queue's round-robin between cells
    frozen_version_id: Mapped[int | None] = mapped_column(
        ForeignKey("program_versions.id", use_alter=True, name="fk_cells_frozen_version_id_program_versions")
    )
    frozen_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    frozen_by_key_id: Mapped[int | None] = mapped_column(ForeignKey("api_keys.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    task: Mapped[Task] = relationship(lazy="joined")

    @property
    def dev_seeds(self) -> range:
        return range(self.dev_seed_lo, self.dev_seed_hi + 1)

    @property
    def sealed_seeds(self) -> range:
        return range(self.sealed_seed_lo, self.sealed_seed_hi + 1)
