from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel

from server.catalog.models import Cell, Task


class TaskOut(BaseModel):
    id: str
    suite: str
    backend: str
    env_name: str
    intent: str
    horizon: int
    cameras: list[str]

    @classmethod
    def of(cls, task: Task) -> "TaskOut":
        return cls(id=task.id, suite=task.suite_id, backend=task.suite.backend, env_name=task.env_name,
                   intent=task.intent, horizon=task.horizon, cameras=task.cameras)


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

    @classmethod
    def of(cls, cell: Cell) -> "CellOut":
        return cls(id=cell.id, task=cell.task_id, axis=cell.axis, arm=cell.arm, intent=cell.intent,
                   dev_seeds=(cell.dev_seed_lo, cell.dev_seed_hi), budgets=cell.budgets,
                   frozen_version=cell.frozen_version_id, frozen_at=cell.frozen_at)


class BriefOut(BaseModel):
    cell: str
    intent: str
    cameras: list[str]
    horizon: int
    dev_seeds: tuple[int, int]
    budgets: dict
    packs: list[str]
    text: str
