"""Stopping `encore serve` stops what it started. SIGTERM: the server, its workers and their zygotes are
gone within 10 s, and a running episode is handed back untouched. SIGKILL of the server alone: its workers
notice and stop within 10 s (their zygotes with them). A standalone `encore worker` has no server to lose."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import select

from core.database import make_engine, make_sessionmaker
from core.models.runs import Episode
from tests.conftest import PICK_PLACE_CELL
from tests.live import LiveServer, encore, http_processes, worker_processes
from tests.test_escapes import children_of

pytestmark = pytest.mark.e2e
STOPS_WITHIN = 10.0
SLEEPER = "import time\n\ndef run(api):\n    api.eef()\n    time.sleep(300)\n"


def start_time(pid: int) -> str | None:
    """The process's start time (tells it from a later one with the same pid); None once it is gone
    or a zombie (dead, waiting for a parent that may never reap it)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] in "ZX" else fields[19]


def tree(pid: int) -> dict[int, str]:
    """pid -> start time of the process and everything below it."""
    found, todo = {}, [pid]
    while todo:
        current = todo.pop()
        if (started := start_time(current)) is not None:
            found[current] = started
            todo.extend(children_of(current))
    return found


def niceness(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16])


def left(processes: dict[int, str]) -> list[int]:
    return [pid for pid, started in processes.items() if start_time(pid) == started]


def wait_until(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if value := predicate():
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def workers_ready(server: LiveServer, count: int) -> dict[int, str]:
    """Once every worker runs its zygote: the whole process tree below the server."""
    def ready():
        workers = worker_processes(server.process.pid)
        return len(workers) == count and all(children_of(w) for w in workers)

    wait_until(ready, 120, f"{count} workers with their zygotes")
    return tree(server.process.pid)


def program_running(server: LiveServer) -> int:
    """Start a development episode that runs for minutes; returns its id once its program is running."""
    program = server.directory / "sleeper.py"
    program.write_text(SLEEPER)
    version = json.loads(encore("submit", str(program), "--cell", PICK_PLACE_CELL, "--json", env=server.env).stdout)
    run = json.loads(encore("dev-run", str(version["id"]), "--seeds", "51", "--json", env=server.env).stdout)
    # a program runs below a worker's zygote (through its PID-namespace keeper), under its seccomp filter;
    # the zygote's probe also forks short-lived children, which are not it
    wait_until(lambda: any(jailed(pid) for pid in tree(server.process.pid)), 120, "the program to start")
    return episode_of(server, run["id"]).id


def jailed(pid: int) -> bool:
    try:
        return "Seccomp:\t2" in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def episode_of(server: LiveServer, run_id: int) -> Episode:
    engine = make_engine(server.database_url)
    with make_sessionmaker(engine)() as session:
        episode = session.scalar(select(Episode).where(Episode.run_id == run_id))
    engine.dispose()
    return episode


def episode_by_id(server: LiveServer, episode_id: int) -> Episode:
    engine = make_engine(server.database_url)
    with make_sessionmaker(engine)() as session:
        episode = session.get(Episode, episode_id)
    engine.dispose()
    return episode


def gone_within(processes: dict[int, str], started: float) -> float:
    wait_until(lambda: not left(processes), STOPS_WITHIN - (time.monotonic() - started) + 0.5,
               f"processes {left(processes)} to exit")
    elapsed = time.monotonic() - started
    assert elapsed <= STOPS_WITHIN, elapsed
    return elapsed


def test_sigterm_stops_the_server_its_workers_and_zygotes_and_hands_the_episode_back(tmp_path):
    server = LiveServer(tmp_path, workers=2).start()
    try:
        episode_id = program_running(server)
        processes = workers_ready(server, 2)
        assert len(processes) >= 6 and any(jailed(pid) for pid in processes)  # server, 2 workers, 2 zygotes, the program
        assert len(http_processes(server.process.pid)) == min(2, os.cpu_count())  # ENCORE_HTTP_PROCESSES' default
        # the lowest priority (ENCORE_WORKER_NICE, 19): workers, their zygotes and the program
        below = [pid for worker in worker_processes(server.process.pid) for pid in tree(worker)]
        assert all(niceness(pid) == 19 for pid in below), {pid: niceness(pid) for pid in processes}
        started = time.monotonic()
        server.process.send_signal(signal.SIGTERM)
        gone_within(processes, started)
        assert server.process.wait(1) == 128 + signal.SIGTERM
        episode = episode_by_id(server, episode_id)
        assert (episode.state, episode.lease_owner, episode.exit_reason) == ("queued", None, None), server.log()
        assert "handed back on shutdown" in server.log_path.read_text()
    finally:
        if server.process.poll() is None:
            server.process.kill()


def test_workers_stop_when_their_server_is_killed(tmp_path):
    server = LiveServer(tmp_path, workers=1).start()
    try:
        episode_id = program_running(server)
        processes = tree(server.process.pid)
        below = {pid: t for pid, t in processes.items() if pid != server.process.pid}  # its HTTP processes too
        started = time.monotonic()
        server.process.kill()
        server.process.wait()
        gone_within(below, started)
        episode = episode_by_id(server, episode_id)
        assert (episode.state, episode.lease_owner) == ("queued", None)  # handed back, not left leased
    finally:
        if server.process.poll() is None:
            server.process.kill()


def test_a_standalone_worker_outlives_whoever_started_it(tmp_path):
    server = LiveServer(tmp_path, workers=0).start()  # migrates the database; no workers of its own
    try:
        env = {**server.env, "ENCORE_DATABASE_URL": server.database_url}
        launcher = subprocess.run(
            ["sh", "-c", f'"{sys.executable}" -m server.cli.main worker --name alone >/dev/null 2>&1 & echo $!'],
            env=env, capture_output=True, text=True, check=True)
        pid = int(launcher.stdout)  # its parent, the shell, is gone already
        wait_until(lambda: children_of(pid), 120, "the worker's zygote")
        time.sleep(3)
        assert start_time(pid) is not None, "a worker without --supervisor stopped when its parent did"
        os.kill(pid, signal.SIGTERM)
        wait_until(lambda: start_time(pid) is None, STOPS_WITHIN, "the standalone worker to stop on SIGTERM")
    finally:
        server.stop()
