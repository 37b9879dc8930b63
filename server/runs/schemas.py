"""Run and episode views. What goes into them for a caller is decided in server/runs/visibility.py."""

from __future__ import annotations

from datetime import datetime

from typing import Annotated

from pydantic import BaseModel, Field

Seed = Annotated[int, Field(ge=0, le=2**31 - 1)]


class RunIn(BaseModel):
    seeds: Annotated[str, Field(max_length=1000)] | Annotated[list[Seed], Field(max_length=100)] | None = Field(
        default=None, description="seeds of the development band, as a list or like '51-55,60'; default: all"
    )


class EpisodeOut(BaseModel):
    id: int
    seed: int
    state: str
    attempt: int
    success: bool | None = Field(default=None, description=(
        "the benchmark's success predicate: for admins; for a development episode, to agents only where the cell's "
        "development feedback is on; for a sealed one, to everyone once its band is released"))
    exit_reason: str | None = None
    steps: int | None = None
    sim_time: float | None = None
    wall_time: float | None = None
    calls: dict | None = None
    error: str | None = None
    infra_errors: int = 0


class EpisodeDetail(EpisodeOut):
    run: int
    output: str | None = None
    trace: list | None = None
    environment: dict | None = None
    timing: dict | None = None
    initial_state: dict | None = Field(
        default=None, description="a rig episode's record before its program started: each arm's state and each "
                                  "camera's frame (sha256, intrinsics K, extrinsics T_base_cam)")
    video: str | None = Field(default=None, description="sha256 of the episode's video (WebM) from a scene camera "
                                                     "(admins only)")
    finished_at: datetime | None = None
    infrastructure: list[dict] | None = Field(
        default=None, description="each failed attempt of the worker (admins only)")


class RunOut(BaseModel):
    id: int
    cell: str
    version: int = Field(description="the version's id")
    version_ref: str = Field(description="the version as CELL@NUMBER")
    kind: str
    seeds: list[int]
    state: str  # queued | running | done
    counts: dict[str, int]
    finished: int
    total: int
    successes: int | None
    created_at: datetime
    finished_at: datetime | None
    episodes: list[EpisodeOut] | None
