"""`encore serve`: migrate, load the built-in catalog, start local workers, serve HTTP."""

from __future__ import annotations

import logging
import signal

import uvicorn

from server.agents.runner import AgentRunner
from server.app import create_app
from server.auth.service import create_key, has_admin
from server.catalog.service import sync_builtin
from core.config import Settings
from core.database import make_engine, make_sessionmaker, transaction, upgrade
from worker.executors import make_executor

log = logging.getLogger("encore.serve")
HTTP_GRACE_SECONDS = 2  # open requests and event streams get this long; the workers' grace follows


def prepare(settings: Settings) -> str | None:
    """Migrate and load the catalog; returns a new admin key if the database had none."""
    settings.ensure_data_dir()
    url = settings.resolved_database_url()
    upgrade(url)
    factory = make_sessionmaker(make_engine(url))
    with transaction(factory) as session:
        sync_builtin(session)
        if has_admin(session):
            return None
        _key, plaintext = create_key(session, "admin", [], name="first admin (created by encore serve)")
    key_file = settings.data_dir / "admin.key"
    key_file.write_text(plaintext + "\n")
    key_file.chmod(0o600)
    return plaintext


def serve(settings: Settings) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    admin_key = prepare(settings)
    base = f"http://{settings.host}:{settings.port}"
    print(f"Encore on {base}", flush=True)
    print(f"  database   {settings.resolved_database_url()}", flush=True)
    print(f"  workers    {settings.workers} ({settings.executor})", flush=True)
    print(f"  API docs   {base}/docs", flush=True)
    print(f"  dashboard  {base}/", flush=True)
    if admin_key:
        print(f"  admin key  {admin_key}  (also in {settings.data_dir / 'admin.key'})", flush=True)
    executor = agents = None
    # uvicorn shuts down on SIGTERM, then raises it again: with the default action the process would die
    # there, before the workers are stopped. This handler turns it into an exit that runs the finally.
    signal.signal(signal.SIGTERM, _exit_on_signal)
    try:
        executor = make_executor(settings).start()
        agents = AgentRunner(settings, f"http://127.0.0.1:{settings.port}", settings.agent_concurrency).start()
        uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info",
                    timeout_graceful_shutdown=HTTP_GRACE_SECONDS)
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):  # stopping is bounded; a second signal must not cut it short
            signal.signal(sig, signal.SIG_IGN)
        if agents is not None:
            agents.stop()
        if executor is not None:
            executor.stop()


def _exit_on_signal(signum, _frame) -> None:
    raise SystemExit(128 + signum)
