"""Fair sharing of workers between agents: N agents (one agent key and one cell each) all queue a
development run of the whole band at once against a live `encore serve`, and this measures how long
each waits for its first finished episode, and how many episodes of other cells finished before it.

    .venv/bin/python -m bench.fairness [--agents 50] [--workers 2] [--seeds 51-65]

With round-robin claims every agent's first episode is among the first N to finish (whatever order
the runs came in); a first-come queue would make the last agent wait for everyone's whole band.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

from tests.live import LiveServer, encore

PROGRAM = "def run(api):\n    api.eef()\n"  # a short episode: the queue, not the simulation, is measured


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seeds", default="51-65")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as directory:
        server = LiveServer(Path(directory), workers=args.workers, ENCORE_AGENT_CONCURRENCY="0").start()
        try:
            print(json.dumps(measure(server, args.agents, args.seeds), indent=1))
        finally:
            server.stop()


def measure(server: LiveServer, agents: int, seeds: str) -> dict:
    admin = {"Authorization": f"Bearer {server.env['ENCORE_KEY']}"}
    cells = [c["id"] for c in httpx.get(f"{server.url}/api/v1/cells", headers=admin, timeout=30).json()
             if c["development"]["episodes"]["budget"] > 0][:agents]
    keys = [encore("keys", "create", "--role", "agent", "--cell", cell, env=server.env).stdout.strip() for cell in cells]

    def start(cell_key):
        cell, key = cell_key
        headers = {"Authorization": f"Bearer {key}"}
        version = httpx.post(f"{server.url}/api/v1/cells/{cell}/versions", json={"source": PROGRAM}, headers=headers,
                             timeout=60).json()
        run = httpx.post(f"{server.url}/api/v1/versions/{version['ref']}/runs", json={"seeds": seeds}, headers=headers,
                         timeout=60)
        assert run.status_code == 202, run.text
        return run.json()["id"], headers

    started = time.monotonic()
    with ThreadPoolExecutor(8) as pool:
        runs = list(pool.map(start, zip(cells, keys)))
    queued = time.monotonic() - started
    first: dict[int, float] = {}
    finished_before: dict[int, int] = {}
    while len(first) < len(runs):
        total = 0
        states = [httpx.get(f"{server.url}/api/v1/runs/{run_id}", headers=headers, timeout=30).json()
                  for run_id, headers in runs]
        total = sum(s["finished"] for s in states)
        for (run_id, _), state in zip(runs, states):
            if state["finished"] and run_id not in first:
                first[run_id], finished_before[run_id] = time.monotonic() - started, total
        time.sleep(0.2)
    waits = sorted(first.values())
    return {"agents": len(runs), "episodes_each": len(runs and states[0]["seeds"]), "seconds_to_queue_all": round(queued, 2),
            "first_episode_seconds": {"median": round(statistics.median(waits), 2), "max": round(waits[-1], 2)},
            "episodes_finished_when_the_last_agent_got_its_first": max(finished_before.values())}


if __name__ == "__main__":
    main()
