from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field

from server.auth.service import Principal
from server.catalog import development
from core.models.catalog import Cell, Task


class TaskOut(BaseModel):
    id: str
    suite: str
    backend: str | None = Field(default=None, description="the simulator backend (admins only)")
    env_name: str | None = Field(default=None, description="the benchmark's own task name (admins only)")
    intent: str
    horizon: int
    cameras: list[str]

    @classmethod
    def of(cls, task: Task, principal: Principal) -> "TaskOut":
        """An agent is told what its brief tells, not which benchmark task or simulator is behind it."""
        internals = {"backend": task.suite.backend, "env_name": task.env_name} if principal.is_admin else {}
        return cls(id=task.id, suite=task.suite_id, intent=task.intent, horizon=task.horizon, cameras=task.cameras,
                   **internals)


class Allowance(BaseModel):
    budget: int
    used: int
    left: int


class DevelopmentOut(BaseModel):
    """What the cell's development may still use (server/catalog/development.py)."""

    episodes: Allowance = Field(description="development episodes, queued or run, in all")
    versions: Allowance = Field(description="program versions in all")
    queued: int = Field(description="development episodes waiting to start")
    queue_cap: int = Field(description="at most this many may wait at once")
    feedback: bool = Field(description="whether agents are shown development success (an ablation; normally off)")

    @classmethod
    def of(cls, d: development.Development) -> "DevelopmentOut":
        return cls(episodes=Allowance(budget=d.episodes.budget, used=d.episodes.used, left=d.episodes.left),
                   versions=Allowance(budget=d.versions.budget, used=d.versions.used, left=d.versions.left),
                   queued=d.queued, queue_cap=d.queue_cap, feedback=d.feedback)


class DevelopmentIn(BaseModel):
    """An admin's settings for a cell's development; a field left out stays as it is."""

    episodes: int | None = Field(default=None, ge=0, le=development.MAX_BUDGET,
                                 description="development episodes in all (0: the verification loop removed)")
    versions: int | None = Field(default=None, ge=0, le=development.MAX_BUDGET, description="program versions in all")
    feedback: bool | None = Field(default=None, description="show agents whether development episodes succeeded")


class CellOut(BaseModel):
    id: str
    task: str
    axis: str
    arm: str
    intent: str
    dev_seeds: tuple[int, int]
    budgets: dict
    frozen_version: int | None
    frozen_at: datetime | None
    development: DevelopmentOut

    @classmethod
    def of(cls, cell: Cell, state: development.Development) -> "CellOut":
        return cls(id=cell.id, task=cell.task_id, axis=cell.axis, arm=cell.arm, intent=cell.intent,
                   dev_seeds=(cell.dev_seed_lo, cell.dev_seed_hi), budgets=cell.budgets,
                   frozen_version=cell.frozen_version_id, frozen_at=cell.frozen_at,
                   development=DevelopmentOut.of(state))


class BriefOut(BaseModel):
    cell: str
    intent: str
    cameras: list[str]
    horizon: int
    dev_seeds: tuple[int, int]
    budgets: dict
    packs: list[str]
    development: DevelopmentOut
    text: str
