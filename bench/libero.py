"""LIBERO-PRO through real LIBERO workers and the database: the reference programs in examples/libero/ on
their cells' whole development band; per suite, the median episode wall time of a fixed probe program
split by where it went (setup, physics, rendering, the program, the video, the harness); and, with
--sealed, a 50-episode sealed band's wall time with one and with two workers.

Run it in the LIBERO environment (its workers are this interpreter's):

    .venv-libero/bin/python bench/libero.py [--sealed] [--workers 1,2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

from _service import ADMIN, ROOT, deployment, wait_for

sys.path[:] = [p for p in sys.path if p != str(ROOT / "bench")]  # this file's name would hide the libero package

from server.catalog import builtin
from core.database import transaction
from server.programs.service import freeze, submit
from core.models.runs import Run
from server.runs.service import create_dev_run, create_sealed_run

PARTS = ("setup", "physics", "rendering", "program", "video", "harness")
PROBE_SEEDS = "51-55"
PROBE_TASKS = ("lp.spatial.0", "lp.object.0", "lp.goal.0")
PROBE = """
def run(api):
    api.capture("agentview")
    start = api.eef()["pos"]
    for dz in (0.05, 0.0, 0.05, 0.0):
        api.move([start[0], start[1], start[2] + dz])
    api.grip(0.0)
    api.grip(0.08)
    api.capture("robot0_eye_in_hand")
"""


def cell_of(path) -> str:
    return path.read_text().splitlines()[0].removeprefix("# cell: ").strip()


def split(episodes) -> str:
    medians = [statistics.median((e.timing or {}).get(p, 0.0) for e in episodes) for p in PARTS]
    return " ".join(f"{m:>9.3f}" for m in medians) + f" {statistics.median(e.wall_time for e in episodes):>7.3f}"


def header(first: str) -> str:
    return f"{first} " + " ".join(f"{p:>9}" for p in PARTS) + f" {'total':>7}"


def development(programs) -> None:
    with deployment(workers=1) as sessions:
        runs = {}
        with transaction(sessions) as session:
            for path in programs:
                version, _ = submit(session, ADMIN, cell_of(path), path.read_text())
                runs[path.name] = (cell_of(path), create_dev_run(session, ADMIN, version.id, None).id)
            probes = {}
            for task_id in PROBE_TASKS:
                version, _ = submit(session, ADMIN, builtin.cell_id(task_id, "stock", "k0"), PROBE)
                probes[task_id] = create_dev_run(session, ADMIN, version.id, PROBE_SEEDS).id
        started = time.monotonic()
        wait_for(sessions, [r for _, r in runs.values()] + list(probes.values()), timeout=3600)
        elapsed = time.monotonic() - started
        with sessions() as session:
            print(header(f"{'program':<36} {'cell':<26} {'success':>9}  median s:"))
            for name, (cell, run_id) in runs.items():
                episodes = session.get(Run, run_id).episodes
                wins = sum(bool(e.success) for e in episodes)
                print(f"{name:<36} {cell:<26} {wins:>4}/{len(episodes):<4}" + " " * 11 + split(episodes))
            print(f"\nper suite, task 0, a probe program (2 captures, 4 moves, 2 grips) on seeds {PROBE_SEEDS}, median s:")
            print(header(f"{'task':<16} {'exit':<10}"))
            for task_id, run_id in probes.items():
                episodes = session.get(Run, run_id).episodes
                print(f"{task_id:<16} {episodes[0].exit_reason:<10} {split(episodes)}")
        print(f"\nall of it with one worker: {elapsed:.1f} s (each worker builds a task's scene once, then resets by state)")


def sealed_band(program, workers: int) -> None:
    with deployment(workers=workers) as sessions:
        with transaction(sessions) as session:
            version, _ = submit(session, ADMIN, cell_of(program), program.read_text())
            freeze(session, ADMIN, version.id)
            run_id = create_sealed_run(session, ADMIN, cell_of(program)).id
        started = time.monotonic()
        wait_for(sessions, [run_id], timeout=7200)
        elapsed = time.monotonic() - started
        with sessions() as session:
            episodes = session.get(Run, run_id).episodes
            wins = sum(bool(e.success) for e in episodes)
            print(f"sealed band of {cell_of(program)}: {len(episodes)} episodes, {wins} successes, "
                  f"{elapsed:.1f} s with {workers} worker(s); per episode median {split(episodes)}")


def main() -> None:
    from worker.backends import available

    if "libero" not in available():
        sys.exit("run this in the LIBERO environment: .venv-libero/bin/python bench/libero.py")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sealed", action="store_true", help="also time a 50-episode sealed band")
    parser.add_argument("--workers", default="1,2", help="worker counts for the sealed band (default 1,2)")
    parser.add_argument("--no-dev", action="store_true", help="skip the development bands and the probe")
    args = parser.parse_args()
    programs = sorted((ROOT / "examples" / "libero").glob("*.py"))
    if not args.no_dev:
        development(programs)
    if args.sealed:
        print(header(f"\n{'':<0}"))
        for count in (int(n) for n in args.workers.split(",")):
            sealed_band(programs[0], count)


if __name__ == "__main__":
    main()
