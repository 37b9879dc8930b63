"""`encore serve`: migrate, load the built-in catalog, start local workers, serve HTTP."""

from __future__ import annotations

import logging
import os
import signal
import threading
import time

import uvicorn
from uvicorn.supervisors import Multiprocess

from server.agents.runner import AgentRunner
from server.app import SERVER_PID_ENV, SETTINGS_ENV, create_app, frozen
from server.auth.service import create_key, has_admin
from server.catalog.service import sync_builtin
from server.packs.service import builtin_progress, enqueue_builtin_recordings
from core.config import Settings
from core.database import make_engine, make_sessionmaker, transaction, upgrade
from worker.executors import make_executor

log = logging.getLogger("encore.serve")
HTTP_GRACE_SECONDS = 2  # open requests and event streams get this long; the workers' grace follows
PROGRESS_SECONDS = 5.0


def prepare(settings: Settings) -> str | None:
    """Migrate and load the catalog; returns a new admin key if the database had none."""
    settings.ensure_data_dir()
    url = settings.resolved_database_url()
    upgrade(url)
    factory = make_sessionmaker(make_engine(url))
    with transaction(factory) as session:
        sync_builtin(session)
        if settings.builtin_demos and (queued := enqueue_builtin_recordings(session)):
            log.info("queued %d record jobs: the built-in tasks' demonstrations, recorded and distilled into packs "
                     "by the workers", len(queued))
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
        threading.Thread(target=report_builtin_packs, args=(settings,), name="builtin-packs", daemon=True).start()
        agents = AgentRunner(settings, f"http://127.0.0.1:{settings.port}", settings.agent_concurrency).start()
        serve_http(settings)
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):  # stopping is bounded; a second signal must not cut it short
            signal.signal(sig, signal.SIG_IGN)
        if agents is not None:
            agents.stop()
        if executor is not None:
            executor.stop()


def serve_http(settings: Settings) -> None:
    """The HTTP API and dashboard: in this process, or in `http_processes` processes sharing its socket
    (each with its own interpreter and GIL, its own pool, and these settings)."""
    options = dict(host=settings.host, port=settings.port, log_level="info", timeout_graceful_shutdown=HTTP_GRACE_SECONDS)
    if settings.http_processes == 1:
        uvicorn.run(frozen(create_app(settings)), **options)
        return
    # ENCORE_HTTP_THREADS is the server's, shared out: its database connections stay as many as with one process.
    shared = settings.model_copy(update={"http_threads": -(-settings.http_threads // settings.http_processes)})
    os.environ[SETTINGS_ENV], os.environ[SERVER_PID_ENV] = shared.model_dump_json(), str(os.getpid())
    config = uvicorn.Config("server.app:app_from_environment", factory=True, workers=settings.http_processes, **options)
    supervisor = _Supervisor(config, sockets=[config.bind_socket()])
    supervisor.run()  # until a signal; it restarts an HTTP process that dies
    if supervisor.terminated:  # exits as the one-process server does: 143 on SIGTERM, 0 on Ctrl-C
        raise SystemExit(128 + signal.SIGTERM)


class _Supervisor(Multiprocess):
    """uvicorn's supervisor of HTTP processes, remembering whether SIGTERM stopped it."""

    terminated = False

    def handle_term(self) -> None:
        self.terminated = True
        super().handle_term()


def report_builtin_packs(settings: Settings, every: float = PROGRESS_SECONDS) -> None:
    """Print how the built-in packs' record jobs stand whenever that changes, until all have finished."""
    factory, last = make_sessionmaker(make_engine(settings.resolved_database_url())), None
    while True:
        try:
            with factory() as session:
                progress = builtin_progress(session)
                line = progress.line() if progress.jobs else None
        except Exception:  # a busy database: try again at the next tick
            log.exception("reading the built-in packs' progress failed")
            line, progress = last, None
        if line and line != last:
            print(line, flush=True)
            last = line
        if progress is not None and progress.finished:
            return
        time.sleep(every)


def _exit_on_signal(signum, _frame) -> None:
    raise SystemExit(128 + signum)
