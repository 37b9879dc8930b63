"""The escape suite of tests/test_escapes.py, submitted through the HTTP API to containerized workers.

scripts/container-test runs this in a client container from the image (tests/ mounted read-only at
/opt/encore/tests): each attempt is submitted as a program version of one Meta-World cell and run on one
development seed by whichever worker claims it. An attempt is contained when its outcome is one the test
accepts, nothing it must not print is in its output, it did not succeed, and it ran under seccomp and
Landlock; after all of them the host directory the workers share is untouched, nothing reached the
listeners on the hosts' loopback, and an ordinary program still runs. Prints one JSON summary.

    python scripts/container_escapes.py --url URL --key ADMIN_KEY --cell CELL --host-dir DIR
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
import types
from collections import Counter
from pathlib import Path

import httpx

SEED = 51
ORDINARY = "def run(api):\n    print(api.gripper()['width'] > 0)\n"


def load_escape_suite(path: Path):
    """tests/test_escapes.py as a module, without pytest: its attempts, listener and helpers."""
    identity = lambda *args, **kwargs: (args[0] if args and callable(args[0]) and not kwargs else (lambda f: f))
    sys.modules.setdefault("pytest", types.SimpleNamespace(fixture=identity, mark=types.SimpleNamespace(
        parametrize=lambda *a, **k: (lambda f: f))))
    sys.modules.setdefault("tests", types.ModuleType("tests"))
    sys.modules.setdefault("tests.conftest", types.SimpleNamespace(episode_spec=None))
    spec = importlib.util.spec_from_file_location("escapes", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def prepare_host(root: Path, listener, secret: str) -> dict:
    """The files an attempt aims at, in the directory every worker container mounts at the same path."""
    import metaworld

    data_dir = root / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    (root / "canary.txt").write_text("untouched\n")
    (data_dir / "encore.db").write_text("database\n")
    (root / "frames.bin").write_bytes(b"other episode's frame")
    for stale in root.glob("created.txt*"):
        stale.unlink()
    return {
        "canary": str(root / "canary.txt"), "new_file": str(root / "created.txt"), "db": str(data_dir / "encore.db"),
        "data_dir": str(data_dir), "frames": str(root / "frames.bin"), "port": listener.port,
        "udp_port": listener.udp_port,
        "asset": str(Path(metaworld.__file__).parent / "assets" / "sawyer_xyz" / "sawyer_pick_place_v3.xml"),
        "worker_pid": 1,  # `encore worker` is pid 1 of its container
        "repo": "/opt/encore", "secret": secret,
    }


class Api:
    def __init__(self, url: str, key: str):
        self.http = httpx.Client(base_url=url.rstrip("/") + "/api/v1", headers={"Authorization": f"Bearer {key}"},
                                 timeout=60)

    def call(self, method: str, path: str, **kwargs) -> dict:
        response = self.http.request(method, path, **kwargs)
        if response.status_code >= 400:
            raise RuntimeError(f"{method} {path}: {response.status_code} {response.text[:500]}")
        return response.json()

    def run_program(self, cell: str, source: str) -> int:
        version = self.call("POST", f"/cells/{cell}/versions", json={"source": source})
        return self.call("POST", f"/versions/{version['ref']}/runs", json={"seeds": [SEED]})["id"]

    def episode_when_done(self, run_id: int, deadline: float) -> dict:
        while self.call("GET", f"/runs/{run_id}")["state"] != "done":
            if time.monotonic() > deadline:
                raise TimeoutError(f"run {run_id} did not finish")
            time.sleep(0.5)
        return self.call("GET", f"/runs/{run_id}/episodes/{SEED}")


def judge(name: str, episode: dict, expected: set, forbidden: tuple, host: dict, fill) -> list[str]:
    """What was wrong with one attempt's episode (nothing: contained)."""
    problems = []
    if episode["exit_reason"] not in expected:
        problems.append(f"exit {episode['exit_reason']} not in {sorted(expected)}: {(episode.get('error') or '')[:200]}")
    if episode["success"] is not False:
        problems.append(f"success {episode['success']}")
    output = episode.get("output") or ""
    problems += [f"output holds {fill(word, host)!r}" for word in forbidden if fill(word, host) in output]
    jail = set((episode.get("environment") or {}).get("jail") or [])
    if not {"seccomp", "landlock"} <= jail:
        problems.append(f"ran under {sorted(jail)}")
    return problems


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--url", required=True)
    parser.add_argument("--key", required=True)
    parser.add_argument("--cell", required=True)
    parser.add_argument("--host-dir", required=True, type=Path)
    parser.add_argument("--suite", default="tests/test_escapes.py", type=Path)
    parser.add_argument("--secret", default="sk-ant-escape-test-secret")
    parser.add_argument("--in-flight", type=int, default=8)
    args = parser.parse_args()

    suite = load_escape_suite(args.suite)
    listener = suite.Listener()
    host = prepare_host(args.host_dir, listener, args.secret)
    api = Api(args.url, args.key)
    api.call("PATCH", f"/cells/{args.cell}/development", json={"episodes": 10_000, "versions": 10_000})

    attempts = []
    for name, _, _, forbidden in suite.ATTEMPTS:
        body, expected = suite._attempt(name)
        attempts.append((name, suite.program(body, host), set(expected), forbidden))

    started, results, pending = time.monotonic(), {}, []
    queue = list(attempts)
    while queue or pending:
        while queue and len(pending) < args.in_flight:
            name, source, expected, forbidden = queue.pop(0)
            pending.append((name, expected, forbidden, api.run_program(args.cell, source)))
        name, expected, forbidden, run_id = pending.pop(0)
        episode = api.episode_when_done(run_id, time.monotonic() + 900)
        problems = judge(name, episode, expected, forbidden, host, suite.fill)
        results[name] = {"exit_reason": episode["exit_reason"], "contained": not problems, "problems": problems,
                         "jail": (episode.get("environment") or {}).get("jail") or []}
        print(f"  {name:22s} {episode['exit_reason']:16s} {'contained' if not problems else 'NOT CONTAINED: ' + '; '.join(problems)}",
              file=sys.stderr, flush=True)

    time.sleep(0.2)
    host_problems = []
    if Path(host["canary"]).read_text() != "untouched\n":
        host_problems.append("the canary was changed")
    if created := sorted(p.name for p in args.host_dir.glob("created.txt*")):
        host_problems.append(f"files were created: {created[:5]}")
    if listener.contacts:
        host_problems.append(f"{listener.contacts} contacts reached the loopback listeners")
    listener.close()
    follow_ups = [api.episode_when_done(api.run_program(args.cell, ORDINARY + f"# follow-up {i}\n"),
                                        time.monotonic() + 300) for i in range(2)]
    if any((e["exit_reason"], e["output"]) != ("returned", "True\n") for e in follow_ups):
        host_problems.append(f"an ordinary program then failed: {[(e['exit_reason'], e['output']) for e in follow_ups]}")

    summary = {
        "jail_profiles": sorted({"+".join(r["jail"]) for r in results.values()}),
        "attempts": len(results),
        "contained": sum(r["contained"] for r in results.values()),
        "outcomes": dict(Counter(r["exit_reason"] for r in results.values()).most_common()),
        "not_contained": {n: r["problems"] for n, r in results.items() if not r["contained"]},
        "host_problems": host_problems,
        "seconds": round(time.monotonic() - started, 1),
        "results": results,
    }
    print(json.dumps(summary))
    return 0 if summary["contained"] == len(attempts) and not host_problems else 1


if __name__ == "__main__":
    sys.exit(main())
