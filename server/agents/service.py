"""Agent sessions: queued by an admin, claimed by a runner with a lease, persisted turn by turn."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from server.agents.loop import DEFAULT_LIMITS, Outcome
from core.models.agents import AgentSession
from core.models.auth import ApiKey
from server.auth.service import Principal, create_key, get_in_scope, scoped
from server.catalog.service import get_cell
from core.database import transaction, utcnow
from server.errors import Conflict, Invalid

ACTIVE = ("queued", "running")


def create(session: Session, principal: Principal, cell_id: str, model: str, limits: dict | None) -> AgentSession:
    cell = get_cell(session, principal, cell_id)
    unknown = set(limits or {}) - set(DEFAULT_LIMITS)
    if unknown:
        raise Invalid(f"unknown limits {sorted(unknown)}; known: {', '.join(sorted(DEFAULT_LIMITS))}")
    if cell.frozen_version_id is not None:
        raise Conflict(f"cell {cell.id} is frozen; there is nothing left to develop")
    if session.scalar(select(AgentSession.id).where(AgentSession.cell_id == cell.id, AgentSession.state.in_(ACTIVE))):
        raise Conflict(f"cell {cell.id} already has an agent session under way")
    agent = AgentSession(cell_id=cell.id, model=model, limits={**DEFAULT_LIMITS, **(limits or {})},
                         created_by_key_id=principal.key_id)
    session.add(agent)
    session.flush()
    return agent


AGENT_ERROR = "the session failed on the server; an admin can read why"


def visible_error(principal: Principal, agent: AgentSession) -> str | None:
    """Why a session failed: in full for admins (tracebacks, the model API's answer), which name server
    paths and hosts; to the cell's agent keys only that it failed."""
    if agent.error is None or principal.is_admin:
        return agent.error
    return AGENT_ERROR


def get(session: Session, principal: Principal, session_id: int) -> AgentSession:
    return get_in_scope(session, principal, AgentSession, session_id, "agent session")


def list_sessions(session: Session, principal: Principal, cell_id: str | None = None) -> list[AgentSession]:
    query = select(AgentSession).order_by(AgentSession.id.desc())
    if cell_id:
        query = query.where(AgentSession.cell_id == cell_id)
    return list(session.scalars(scoped(query, AgentSession.cell_id, principal)))


def request_stop(session: Session, principal: Principal, session_id: int) -> AgentSession:
    agent = get(session, principal, session_id)
    if agent.state not in ACTIVE:
        raise Conflict(f"agent session {session_id} is already {agent.state}")
    agent.stop_requested = True
    if agent.state == "queued":
        agent.state, agent.stop_reason, agent.finished_at = "stopped", "stopped", utcnow()
    return agent


# --- the runner's side ------------------------------------------------------------------------------
def claim(factory: sessionmaker[Session], owner: str, lease_seconds: float) -> tuple[int, str] | None:
    """Take the oldest queued session; returns (session id, a fresh agent key scoped to its cell)."""
    now = utcnow()
    with transaction(factory) as session:
        # A runner that vanished leaves its session running with an expired lease: it is failed, not
        # restarted, since a fresh agent on a half-developed cell would not be the same experiment.
        session.execute(update(AgentSession).where(AgentSession.state == "running",
                                                   AgentSession.lease_expires_at < now)
                        .values(state="failed", stop_reason="lost", error="the runner stopped renewing its lease",
                                finished_at=now))
        candidate = session.scalar(select(AgentSession.id).where(AgentSession.state == "queued")
                                   .order_by(AgentSession.id).limit(1).with_for_update(skip_locked=True))
        if candidate is None:
            return None
        taken = session.execute(update(AgentSession).where(AgentSession.id == candidate, AgentSession.state == "queued")
                                .values(state="running", attempt=AgentSession.attempt + 1, lease_owner=owner,
                                        lease_expires_at=now + timedelta(seconds=lease_seconds), started_at=now))
        if taken.rowcount != 1:
            return None
        agent = session.get(AgentSession, candidate)
        _, plaintext = create_key(session, "agent", [agent.cell_id], name=f"agent session {agent.id}")
        return candidate, plaintext


def persist(factory: sessionmaker[Session], session_id: int, outcome: Outcome, tools, lease_seconds: float,
            model: str) -> bool:
    """Store the transcript and counts so far, renew the lease; returns whether a stop was requested."""
    with transaction(factory) as session:
        agent = session.get(AgentSession, session_id)
        _apply(agent, outcome, tools, model)
        agent.lease_expires_at = utcnow() + timedelta(seconds=lease_seconds)
        return agent.stop_requested


def finish(factory: sessionmaker[Session], session_id: int, outcome: Outcome, tools, model: str) -> None:
    with transaction(factory) as session:
        agent = session.get(AgentSession, session_id)
        _apply(agent, outcome, tools, model)
        agent.state = {"frozen": "done", "finished": "done", "stopped": "stopped", "error": "failed"}.get(
            outcome.stop_reason, "stopped")
        agent.stop_reason, agent.error, agent.finished_at = outcome.stop_reason, outcome.error, utcnow()
        agent.frozen_version_id = tools.frozen_version
        agent.lease_owner = agent.lease_expires_at = None
        # The session's key dies with it.
        for key in session.scalars(select(ApiKey).where(ApiKey.name == f"agent session {agent.id}")):
            key.revoked_at = utcnow()


def fail(factory: sessionmaker[Session], session_id: int, error: str) -> None:
    with transaction(factory) as session:
        agent = session.get(AgentSession, session_id)
        agent.state, agent.stop_reason, agent.error, agent.finished_at = "failed", "error", error[-4000:], utcnow()
        for key in session.scalars(select(ApiKey).where(ApiKey.name == f"agent session {agent.id}")):
            key.revoked_at = utcnow()


def _apply(agent: AgentSession, outcome: Outcome, tools, model: str) -> None:
    usage = outcome.usage
    agent.turns, agent.tool_calls = usage.turns, usage.tool_calls
    agent.input_tokens, agent.output_tokens, agent.cache_read_tokens = (usage.input_tokens, usage.output_tokens,
                                                                        usage.cache_read_tokens)
    agent.cost_usd = usage.cost(model)
    agent.versions_submitted, agent.dev_episodes = tools.versions_submitted, tools.dev_episodes
    agent.transcript = outcome.transcript
