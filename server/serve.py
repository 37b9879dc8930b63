"""`encore serve`: migrate, load the built-in catalog, start local workers, serve HTTP."""

from __future__ import annotations

import logging

import uvicorn

from server.agents.runner import AgentRunner
from server.app import create_app
from server.auth.service import create_key, has_admin
from server.catalog.service import sync_builtin
from server.config import Settings
from server.database import make_engine, make_sessionmaker, transaction, upgrade
from worker.executors import make_executor

log = logging.getLogger("encore.serve")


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
    executor = make_executor(settings).start()
    agents = AgentRunner(settings, f"http://127.0.0.1:{settings.port}", settings.agent_concurrency).start()
    try:
        uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
    finally:
        agents.stop()
        executor.stop()
