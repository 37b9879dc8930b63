from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field

from core.models.programs import ProgramVersion


class VersionIn(BaseModel):
    source: str = Field(description="the program's Python source")


class VersionOut(BaseModel):
    ref: str = Field(description="CELL@NUMBER: how to name this version anywhere (CLI, API, MCP)")
    id: int = Field(description="its global id (accepted too)")
    cell: str
    number: int = Field(description="its number in its cell: 1, 2, ...")
    sha256: str
    size: int
    check: dict
    created_at: datetime

    @classmethod
    def of(cls, v: ProgramVersion) -> "VersionOut":
        return cls(ref=f"{v.cell_id}@{v.number}", id=v.id, cell=v.cell_id, number=v.number, sha256=v.sha256, size=v.size, check=v.check,
                   created_at=v.created_at)


class VersionDetail(VersionOut):
    source: str

    @classmethod
    def of(cls, v: ProgramVersion) -> "VersionDetail":
        return cls(**VersionOut.of(v).model_dump(), source=v.source)
