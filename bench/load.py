"""The service under many agents: a live `encore serve` with two workers and N simulated agents, each
with its own key and cell, doing what a coding agent does through the CLI for a bounded time: read the
brief, submit a version, start a 1-3-seed development run, poll it as `encore dev-run --wait` does
(every 0.5 s), read its episodes, and again. Alongside, an admin freezes and seals one more cell and
waits for its band as `encore seal --wait` does (every 1 s).

    .venv/bin/python -m bench.load --agents 50 --seconds 90 [--database sqlite|postgres] [--workers 2]

Prints request latency (p50/p99/max) per route family, as the agents saw it and as the server timed
itself (its Server-Timing header: what the server, not the clients' own processes, took), errors by
family and status or exception, episodes completed per agent (fairness: min/max), the longest time in
which no request finished, and the sealed band's completion time (alone, before the agents start, and
under their load), and the CPU the server and the agents took. Targets (issue 18): status and result
reads p99 <= 50 ms at N = 50 on SQLite and PostgreSQL, no errors, every agent progressing. PostgreSQL
runs in a schema of its own, dropped afterwards.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import random
import re
import resource
import statistics
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter, defaultdict
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import httpx
from sqlalchemy import text

from bench._service import cpu_seconds, machine_yardstick_ms
from core.config import Settings
from core.database import make_engine
from tests.live import LiveServer, http_processes

POSTGRES_URL = os.environ.get("ENCORE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
PROGRAM = "def run(api):\n    api.eef()\n"  # a short episode: the service, not the simulation, is measured
CLI_RUN_POLL = 0.5  # encore dev-run --wait
CLI_SEAL_POLL = 1.0  # encore seal --wait
TIMEOUT = 30.0
AGENTS_PER_PROCESS = 10
FAMILIES = [  # (method, path pattern, family); the status and result reads are the targets
    ("GET", r"/runs/\d+", "status"),
    ("GET", r"/runs/\d+/episodes/\d+", "result"),
    ("GET", r"/cells/[^/]+/brief", "brief"),
    ("POST", r"/cells/[^/]+/versions", "submit"),
    ("POST", r"/versions/[^/]+/runs", "run-create"),
    ("POST", r"/versions/[^/]+/freeze", "freeze"),
    ("POST", r"/cells/[^/]+/seal", "seal"),
]


def family(method: str, path: str) -> str:
    for m, pattern, name in FAMILIES:
        if m == method and re.fullmatch(pattern, path):
            return name
    return f"{method} other"


@dataclass
class Recorder:
    """Every request's family, outcome and duration, as the client saw it and as the server timed itself
    (its Server-Timing header); thread-safe, and merged across the agents' processes."""

    latencies: dict = field(default_factory=lambda: defaultdict(list))
    server: dict = field(default_factory=lambda: defaultdict(list))
    errors: Counter = field(default_factory=Counter)
    finished_at: list = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def record(self, name: str, seconds: float, error: str | None, server_ms: float | None = None) -> None:
        with self.lock:
            self.latencies[name].append(seconds)
            self.finished_at.append(time.monotonic())  # CLOCK_MONOTONIC: the same clock in every process
            if server_ms is not None:
                self.server[name].append(server_ms / 1000)
            if error:
                self.errors[f"{name}: {error}"] += 1

    def data(self) -> dict:
        """What crosses back from an agents' process (the lock does not)."""
        return {"latencies": dict(self.latencies), "server": dict(self.server), "errors": dict(self.errors),
                "finished_at": self.finished_at}

    def merge(self, data: dict) -> None:
        for name, values in data["latencies"].items():
            self.latencies[name].extend(values)
        for name, values in data["server"].items():
            self.server[name].extend(values)
        self.errors.update(data["errors"])
        self.finished_at.extend(data["finished_at"])


def server_ms(response: httpx.Response) -> float | None:
    """The server's own time for the request (server/timing.py), if it said."""
    match = re.search(r"app;dur=([0-9.]+)", response.headers.get("server-timing", ""))
    return float(match.group(1)) if match else None


class Api:
    """One agent's (or the admin's) HTTP client; every request is timed and recorded."""

    def __init__(self, url: str, key: str, recorder: Recorder):
        self.client = httpx.Client(base_url=f"{url}/api/v1", headers={"Authorization": f"Bearer {key}"},
                                   timeout=TIMEOUT)
        self.recorder = recorder

    def call(self, method: str, path: str, expect: tuple[int, ...] = (200,), **kwargs) -> httpx.Response | None:
        name, started = family(method, path), time.perf_counter()
        try:
            response = self.client.request(method, path, **kwargs)
        except httpx.HTTPError as exc:
            self.recorder.record(name, time.perf_counter() - started, type(exc).__name__)
            return None
        error = None if response.status_code in expect else f"{response.status_code} {response.text[:120]}"
        self.recorder.record(name, time.perf_counter() - started, error, server_ms(response))
        return response if error is None else None

    def close(self) -> None:
        self.client.close()


def agent(url: str, key: str, cell: str, deadline: float, recorder: Recorder, rng: random.Random) -> int:
    """One simulated agent until the deadline; returns the development episodes it saw finish."""
    api, episodes, submitted = Api(url, key, recorder), 0, 0
    dev_lo, dev_hi = None, None
    try:
        while time.monotonic() < deadline:
            brief = api.call("GET", f"/cells/{cell}/brief")
            if brief is not None:
                dev_lo, dev_hi = brief.json()["dev_seeds"]
            if dev_lo is None:
                time.sleep(1)
                continue
            submitted += 1
            source = f"# attempt {submitted}\n{PROGRAM}"
            version = api.call("POST", f"/cells/{cell}/versions", expect=(200, 201), json={"source": source})
            if version is None:
                time.sleep(1)
                continue
            for _ in range(rng.randint(1, 2)):  # a version is run once or twice before the next
                if time.monotonic() >= deadline:
                    break
                first = rng.randint(dev_lo, dev_hi - 2)
                seeds = f"{first}-{first + rng.randint(0, 2)}"
                run = api.call("POST", f"/versions/{version.json()['ref']}/runs", expect=(202,), json={"seeds": seeds})
                if run is None:
                    time.sleep(1)
                    continue
                episodes += wait_and_read(api, run.json()["id"], deadline)
    finally:
        api.close()
    return episodes


def agents_process(url: str, group: list[tuple[int, tuple[str, str]]], deadline: float) -> tuple[list[int], dict]:
    """A process's share of the agents, one thread each; their episodes and what they recorded."""
    recorder = Recorder()
    with ThreadPoolExecutor(len(group)) as pool:
        futures = [pool.submit(agent, url, key, cell, deadline, recorder, random.Random(i)) for i, (cell, key) in group]
        episodes = [f.result() for f in futures]
    return episodes, recorder.data()


def wait_and_read(api: Api, run_id: int, deadline: float) -> int:
    """Poll the run the moment it is created (the previous response said it exists) until done, then
    read each episode; returns how many finished."""
    while True:
        state = api.call("GET", f"/runs/{run_id}")
        if state is not None and state.json()["state"] == "done":
            break
        if time.monotonic() >= deadline:
            return state.json()["finished"] if state is not None else 0
        time.sleep(CLI_RUN_POLL)
    run = state.json()
    for episode in run["episodes"] or []:
        api.call("GET", f"/runs/{run_id}/episodes/{episode['seed']}")
    return run["finished"]


def seal_band(admin: Api, cell: str, poll: float = CLI_SEAL_POLL) -> float | None:
    """An admin's sealed evaluation of a cell: submit, freeze, seal, wait for the band; its seconds."""
    version = admin.call("POST", f"/cells/{cell}/versions", expect=(200, 201), json={"source": PROGRAM})
    if version is None or admin.call("POST", f"/versions/{version.json()['ref']}/freeze") is None:
        return None
    started = time.monotonic()
    run = admin.call("POST", f"/cells/{cell}/seal", expect=(202,))
    if run is None:
        return None
    while time.monotonic() - started < 600:
        state = admin.call("GET", f"/runs/{run.json()['id']}")
        if state is not None and state.json()["state"] == "done":
            return time.monotonic() - started
        time.sleep(poll)
    return None


def setup(server: LiveServer, agents: int, backend: str) -> tuple[list[tuple[str, str]], list[str]]:
    """N agent keys, one cell each (budgets that a bounded run cannot spend), and two cells to seal."""
    admin = httpx.Client(base_url=f"{server.url}/api/v1", timeout=60,
                         headers={"Authorization": f"Bearer {server.env['ENCORE_KEY']}"})
    tasks = {t["id"] for t in admin.get("/tasks").json() if t["backend"] == backend}
    cells = [c["id"] for c in admin.get("/cells").json() if c["task"] in tasks]
    if len(cells) < agents + 2:
        raise SystemExit(f"{len(cells)} {backend} cells: at most {len(cells) - 2} agents")
    random.Random(0).shuffle(cells)
    keyed = []
    for cell in cells[:agents]:
        admin.patch(f"/cells/{cell}/development", json={"episodes": 100_000, "versions": 100_000}).raise_for_status()
        response = admin.post("/keys", json={"role": "agent", "cells": [cell], "name": f"load {cell}"})
        response.raise_for_status()
        keyed.append((cell, response.json()["key"]))
    admin.close()
    return keyed, cells[agents:agents + 2]


def progress(message: str) -> None:
    print(f"[load {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * len(ordered)) - 1))]


def _cpu(usage: resource.struct_rusage) -> float:
    return usage.ru_utime + usage.ru_stime


def server_cpu_seconds(pid: int) -> float:
    """The server's CPU time: its own process's and its HTTP processes' (ENCORE_HTTP_PROCESSES), not its
    workers'."""
    return sum(cpu_seconds(p) for p in [pid, *http_processes(pid)])


def measure(server: LiveServer, agents: int, seconds: float, backend: str) -> dict:
    keyed, (baseline_cell, loaded_cell) = setup(server, agents, backend)
    recorder = Recorder()
    admin = Api(server.url, server.env["ENCORE_KEY"], Recorder())
    progress(f"sealing {baseline_cell} alone")
    alone = seal_band(admin, baseline_cell)
    progress(f"sealed band alone: {alone and round(alone, 1)} s; {agents} agents for {seconds:g} s")
    yardstick = machine_yardstick_ms()  # before the load: the agents' queued episodes outlast their window
    server_cpu, load = server_cpu_seconds(server.process.pid), os.getloadavg()[0]
    reaped = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.monotonic()
    deadline = started + seconds
    # The agents run in processes of AGENTS_PER_PROCESS threads each: one process's GIL shared by 50
    # clients would add its own waits to the latencies measured.
    groups = [list(enumerate(keyed))[i:i + AGENTS_PER_PROCESS] for i in range(0, len(keyed), AGENTS_PER_PROCESS)]
    with ProcessPoolExecutor(len(groups), mp_context=multiprocessing.get_context("spawn")) as processes, \
            ThreadPoolExecutor(1) as admin_thread:
        futures = [processes.submit(agents_process, server.url, group, deadline) for group in groups]
        time.sleep(min(5.0, seconds / 4))  # the agents' runs are queued when the band is sealed
        sealed = admin_thread.submit(seal_band, Api(server.url, server.env["ENCORE_KEY"], recorder), loaded_cell)
        episodes = []
        for future in futures:
            seen, data = future.result()
            episodes.extend(seen)
            recorder.merge(data)
        elapsed = time.monotonic() - started  # the agents' window; the sealed band may go on alone
        server_cpu = server_cpu_seconds(server.process.pid) - server_cpu
        sealed_seconds = sealed.result()
    admin.close()
    agents_cpu = _cpu(resource.getrusage(resource.RUSAGE_CHILDREN)) - _cpu(reaped)  # the agents' processes, reaped
    result = summary(recorder, episodes, alone, sealed_seconds, elapsed)
    result["server_cpu"] = {"seconds": round(server_cpu, 1), "share_of_a_core": round(server_cpu / elapsed, 2),
                            "ms_per_request": round(1000 * server_cpu / max(result["requests"], 1), 2)}
    result["agents_cpu"] = {"seconds": round(agents_cpu, 1), "share_of_a_core": round(agents_cpu / elapsed, 2)}
    result["machine_load_average"] = {"start": round(load, 1), "end": round(os.getloadavg()[0], 1),
                                      "cpus": os.cpu_count()}
    result["machine_yardstick_ms"] = yardstick
    return result


def summary(recorder: Recorder, episodes: list[int], alone: float | None, sealed: float | None,
            elapsed: float) -> dict:
    families = {}
    for name, values in sorted(recorder.latencies.items()):
        families[name] = {"requests": len(values), "p50_ms": round(1000 * statistics.median(values), 1),
                          "p99_ms": round(1000 * percentile(values, 0.99), 1), "max_ms": round(1000 * max(values), 1)}
        if own := recorder.server.get(name):  # the server's own time (Server-Timing), without the client's
            families[name] |= {"server_p50_ms": round(1000 * statistics.median(own), 1),
                               "server_p99_ms": round(1000 * percentile(own, 0.99), 1)}
    finished = sorted(recorder.finished_at)
    gaps = [b - a for a, b in zip(finished, finished[1:])]
    return {
        "agents_seconds": round(elapsed, 1),
        "requests": sum(f["requests"] for f in families.values()),
        "requests_per_second": round(sum(f["requests"] for f in families.values()) / elapsed, 1),
        "latency": families,
        "errors": dict(recorder.errors.most_common()),
        "episodes_per_agent": {"min": min(episodes), "median": statistics.median(episodes), "max": max(episodes),
                               "total": sum(episodes),
                               "fairness_min_over_max": round(min(episodes) / max(episodes), 2) if max(episodes) else 0,
                               "agents_without_episodes": sum(1 for e in episodes if e == 0)},
        "longest_gap_without_a_finished_request_s": round(max(gaps, default=0.0), 2),
        "sealed_band_seconds": {"alone": alone and round(alone, 1), "under_load": sealed and round(sealed, 1)},
    }


@contextmanager
def database(kind: str):
    """None for the server's own SQLite file; for PostgreSQL, a fresh schema dropped afterwards."""
    if kind == "sqlite":
        yield None
        return
    schema = f"encore_load_{os.getpid()}_{uuid.uuid4().hex[:6]}"
    engine = make_engine(POSTGRES_URL)
    with engine.begin() as connection:
        connection.execute(text(f'CREATE SCHEMA "{schema}"'))
    try:
        yield f"{POSTGRES_URL}?options=-csearch_path%3D{schema}"
    finally:
        with engine.begin() as connection:
            connection.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        engine.dispose()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=90)
    parser.add_argument("--database", choices=["sqlite", "postgres"], default="sqlite")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--http-processes", type=int, help="the server's HTTP processes (default: the server's)")
    parser.add_argument("--backend", default="metaworld", help="the simulator the agents' cells run on")
    parser.add_argument("--media", action="store_true", help="record episode videos (off: the service is measured)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as directory, database(args.database) as url:
        chosen = {"ENCORE_HTTP_PROCESSES": str(args.http_processes)} if args.http_processes else {}
        server = LiveServer(Path(directory), database_url=url, workers=args.workers, **chosen, ENCORE_AGENT_CONCURRENCY="0",
                            ENCORE_EPISODE_MEDIA=str(args.media).lower()).start()
        try:
            result = measure(server, args.agents, args.seconds, args.backend)
        finally:
            server.stop()
        log = (Path(directory) / "serve.log").read_text().splitlines()
        errors_in_log = [i for i, line in enumerate(log) if "Traceback" in line or " ERROR " in line]
        first_errors = [log[i:i + 30] for i in errors_in_log[:3]]  # with what follows: the traceback
    result = {"agents": args.agents, "database": args.database, "workers": args.workers,
              "http_processes": args.http_processes or Settings().http_processes, **result,
              "server_log_errors": len(errors_in_log), "server_log_first_errors": first_errors}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
