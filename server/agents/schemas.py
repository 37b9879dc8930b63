from __future__ import annotations

from datetime import datetime

from typing import Annotated

from pydantic import BaseModel, Field

from server.params import MAX_INT

from core.models.agents import AgentSession
from server.agents.service import visible_error
from server.auth.service import Principal


class SessionIn(BaseModel):
    model: str = Field(description="an Anthropic model name")
    limits: dict[str, Annotated[int, Field(ge=0, le=MAX_INT)]] = Field(default_factory=dict, description="max_turns, max_output_tokens, max_wall_seconds, "
                                                                     "max_versions, max_dev_episodes, max_tokens_per_turn")


class SessionOut(BaseModel):
    id: int
    cell: str
    model: str
    state: str
    stop_reason: str | None
    error: str | None
    limits: dict
    turns: int
    tool_calls: int
    input_tokens: int
    output_tokens: int
    cost_usd: float | None
    versions_submitted: int
    dev_episodes: int
    frozen_version: int | None
    hours: float | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None

    @classmethod
    def of(cls, a: AgentSession, principal: Principal) -> "SessionOut":
        return cls(id=a.id, cell=a.cell_id, model=a.model, state=a.state, stop_reason=a.stop_reason,
                   error=visible_error(principal, a),
                   limits=a.limits, turns=a.turns, tool_calls=a.tool_calls, input_tokens=a.input_tokens,
                   output_tokens=a.output_tokens, cost_usd=a.cost_usd, versions_submitted=a.versions_submitted,
                   dev_episodes=a.dev_episodes, frozen_version=a.frozen_version_id,
                   hours=round(a.hours, 4) if a.hours is not None else None, created_at=a.created_at,
                   started_at=a.started_at, finished_at=a.finished_at)


class SessionDetail(SessionOut):
    transcript: list

    @classmethod
    def of(cls, a: AgentSession, principal: Principal) -> "SessionDetail":
        return cls(**SessionOut.of(a, principal).model_dump(), transcript=a.transcript or [])
