"""The FastAPI application: routers under /api/v1, domain errors as JSON, the dashboard at /."""

from __future__ import annotations

import ctypes
import gc
import os
import signal
from contextlib import asynccontextmanager
from importlib.metadata import version

import anyio
import anyio.to_thread
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy import text
from sqlalchemy.orm import Session, sessionmaker

from server.agents.endpoints import router as agents_router
from server.auth.endpoints import router as keys_router
from server.catalog.endpoints import router as catalog_router
from core.config import Settings
from core.database import POOL_OVERFLOW, make_engine, make_sessionmaker, readers_of
from server import error_handlers
from server import openapi
from server.errors import DomainError
from server.jobs.endpoints import router as jobs_router
from server.leaderboard.endpoints import router as leaderboard_router
from server.packs.endpoints import router as packs_router
from server.programs.endpoints import router as programs_router
from server.runs.endpoints import router as runs_router
from server.timing import ServerTiming
from server.trials.endpoints import router as trials_router
from web.pages import router as pages_router

API_PREFIX = "/api/v1"
SETTINGS_ENV = "ENCORE_SERVE_SETTINGS"  # `encore serve`'s settings, for its HTTP processes (server/cli/serve.py)
SERVER_PID_ENV = "ENCORE_SERVE_PID"  # and its pid
PR_SET_PDEATHSIG = 1


def create_app(settings: Settings, sessions: sessionmaker[Session] | None = None) -> FastAPI:
    app = FastAPI(
        title="Encore",
        version=version("encore"),
        description="Sandboxed evaluation of robot policy programs written by coding agents.",
        lifespan=_threads_for(settings),
    )
    app.state.settings = settings
    app.state.sessions = sessions or make_sessionmaker(
        make_engine(settings.resolved_database_url(), pool_size=settings.http_threads))
    app.state.readers = readers_of(app.state.sessions)  # for GET requests (server/routing.py)
    # Requests wait here, on the event loop, for a database session (server/dependencies.py): one
    # holding a session then always finds a thread and a connection to finish with.
    app.state.database_slots = anyio.CapacityLimiter(settings.http_threads)
    for router in (keys_router, catalog_router, programs_router, runs_router, packs_router, jobs_router,
                   leaderboard_router, agents_router, trials_router):
        app.include_router(router, prefix=API_PREFIX)
    app.include_router(pages_router)
    openapi.install(app)
    app.add_middleware(ServerTiming)

    @app.exception_handler(DomainError)
    async def domain_error(_request: Request, exc: DomainError):
        return JSONResponse(status_code=exc.status_code, content={"detail": exc.message, **exc.extra})

    error_handlers.install(app)

    @app.get(f"{API_PREFIX}/health", tags=["meta"])
    def health():
        with app.state.sessions() as session:
            session.execute(text("SELECT 1"))
        return {"status": "ok"}

    return app


def app_from_environment() -> FastAPI:
    """The app of one of `encore serve`'s HTTP processes. Such a process ends with its server, however the
    server dies: the kernel sends it SIGTERM then (a SIGKILLed server would otherwise leave it serving)."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != int(os.environ[SERVER_PID_ENV]):  # it died before the line above
        os.kill(os.getpid(), signal.SIGTERM)
    return frozen(create_app(Settings.model_validate_json(os.environ[SETTINGS_ENV])))


def frozen(app: FastAPI) -> FastAPI:
    """`app`, with what the process holds by now (modules, the ORM's mappers, routes, schemas: some 300,000
    objects that live as long as it does) moved out of the garbage collector's sight. A full collection
    stops every request in the process while it runs: under bench/load.py's 50 agents it took 120-170 ms
    a few times a minute, the requests' p99, and 12-15 ms with the startup heap frozen."""
    gc.collect()
    gc.freeze()
    return app


def _threads_for(settings: Settings):
    """The request threads: one for each database slot, and POOL_OVERFLOW more for work outside them
    (the health check, dashboard pages and event streams that open sessions of their own)."""
    @asynccontextmanager
    async def lifespan(_app: FastAPI):
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.http_threads + POOL_OVERFLOW
        yield

    return lifespan
