"""Runs queued agent sessions: each a fresh DevelopmentLoop whose tools speak to this server's HTTP
API with a key scoped to the one cell. Agents wait on a model, not on a CPU, so they run in threads
of their own, apart from the episode workers they give work to."""

from __future__ import annotations

import logging
import os
import socket
import threading
import traceback

from server.agents import service
from server.agents.loop import DevelopmentLoop
from core.models.agents import AgentSession
from server.agents.tools import CellTools
from core.config import Settings
from core.database import make_engine, make_sessionmaker

log = logging.getLogger("encore.agents")
LEASE_SECONDS = 300.0
POLL_SECONDS = 1.0


class AgentRunner:
    def __init__(self, settings: Settings, api_url: str, concurrency: int, client_factory=None):
        self.settings, self.api_url, self.concurrency = settings, api_url, concurrency
        self.factory = make_sessionmaker(make_engine(settings.resolved_database_url()))
        self.client_factory = client_factory  # the Anthropic client; None: the SDK's, from the environment
        self.owner = f"{socket.gethostname()}:{os.getpid()}:agents"
        self._stop = threading.Event()
        self._stop_requested: set[int] = set()  # sessions an admin asked to stop
        self._threads = [threading.Thread(target=self._loop, name=f"agent-runner-{i}", daemon=True)
                         for i in range(concurrency)]

    def start(self) -> "AgentRunner":
        for thread in self._threads:
            thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            claimed = service.claim(self.factory, self.owner, LEASE_SECONDS)
            if claimed is None:
                self._stop.wait(POLL_SECONDS)
                continue
            session_id, key = claimed
            try:
                self.run_session(session_id, key)
            except Exception:
                log.exception("agent session %s failed", session_id)
                service.fail(self.factory, session_id, traceback.format_exc())

    def run_session(self, session_id: int, key: str) -> None:
        with self.factory() as db:
            agent = db.get(AgentSession, session_id)
            cell, model, limits = agent.cell_id, agent.model, dict(agent.limits)
        tools = CellTools(self.api_url, key, cell, limits)
        loop = DevelopmentLoop(
            tools, model, limits, client=self.client_factory() if self.client_factory else None,
            on_turn=lambda outcome: self._persist(session_id, outcome, tools, model),
            should_stop=lambda: session_id in self._stop_requested or self._stop.is_set(),
        )
        log.info("agent session %s on %s with %s", session_id, cell, model)
        try:
            outcome = loop.run()
        finally:
            tools.close()
        service.finish(self.factory, session_id, outcome, tools, model)
        log.info("agent session %s ended: %s", session_id, outcome.stop_reason)

    def _persist(self, session_id: int, outcome, tools, model: str) -> None:
        if service.persist(self.factory, session_id, outcome, tools, LEASE_SECONDS, model):
            self._stop_requested.add(session_id)
