from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field

from core.models.auth import ApiKey


class KeyIn(BaseModel):
    role: str = Field(description="admin, agent, or judge (marks the human-judged trials of its cells)")
    cells: list[str] = Field(default_factory=list, description="the cells an agent key may see")
    name: str = ""


class KeyOut(BaseModel):
    id: int
    prefix: str
    role: str
    name: str
    cells: list[str]
    created_at: datetime
    revoked: bool

    @classmethod
    def of(cls, key: ApiKey) -> "KeyOut":
        return cls(id=key.id, prefix=key.prefix, role=key.role, name=key.name, cells=key.cell_ids,
                   created_at=key.created_at, revoked=key.revoked_at is not None)


class NewKeyOut(KeyOut):
    key: str = Field(description="the secret; shown once")


class WhoAmI(BaseModel):
    key_id: int
    role: str
    cells: list[str]
