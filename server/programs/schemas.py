from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field

from server.programs.models import ProgramVersion


class VersionIn(BaseModel):
    source: str = Field(description="the program's Python source")


class VersionOut(BaseModel):
    id: int
    cell: str
    number: int
    sha256: str
    size: int
    check: dict
    created_at: datetime

    @classmethod
    def of(cls, v: ProgramVersion) -> "VersionOut":
        return cls(id=v.id, cell=v.cell_id, number=v.number, sha256=v.sha256, size=v.size, check=v.check,
                   created_at=v.created_at)


class VersionDetail(VersionOut):
    source: str

    @classmethod
    def of(cls, v: ProgramVersion) -> "VersionDetail":
        return cls(**VersionOut.of(v).model_dump(), source=v.source)
