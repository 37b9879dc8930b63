from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel

from core.models.packs import Demonstration, Pack


class PackOut(BaseModel):
    position: int
    sha256: str
    variant: str
    builder: str
    size: int
    steps: int

    @classmethod
    def of(cls, position: int, pack: Pack) -> "PackOut":
        return cls(position=position, sha256=pack.sha256, variant=pack.variant, builder=pack.builder, size=pack.size,
                   steps=pack.demonstration.steps)


class DemonstrationOut(BaseModel):
    id: int
    task: str
    file_sha256: str
    demo_key: str
    steps: int
    has_images: bool
    packs: dict[str, str]  # variant -> sha256
    created_at: datetime

    @classmethod
    def of(cls, d: Demonstration) -> "DemonstrationOut":
        return cls(id=d.id, task=d.task_id, file_sha256=d.file_sha256, demo_key=d.demo_key, steps=d.steps,
                   has_images=d.has_images, packs={p.variant: p.sha256 for p in d.packs}, created_at=d.created_at)


class IngestOut(BaseModel):
    file_sha256: str
    demonstrations: list[DemonstrationOut]
    cells: list[str]


class AnalysisIn(BaseModel):
    code: str


class AnalysisImage(BaseModel):
    name: str
    png_base64: str


class AnalysisOut(BaseModel):
    exit_reason: str
    output: str
    error: str | None
    images: list[AnalysisImage]
