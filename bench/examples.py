"""The reference programs in examples/ on their cells' whole development band, through a real worker
process and the database; and, for every built-in task, the median episode wall time split by where it
went (setup, physics, rendering, the program, the video, the harness) for a fixed probe program.

    .venv/bin/python bench/examples.py
"""

from __future__ import annotations

import statistics
import time

from _service import ADMIN, ROOT, deployment, wait_for

from server.catalog import builtin
from core.database import transaction
from server.programs.service import submit
from core.models.runs import Run
from server.runs.service import create_dev_run
from worker.backends import available
from server.catalog.builtin import backend_of

PARTS = ("setup", "physics", "rendering", "program", "video", "harness")
PROBE_SEEDS = "51-55"
# The same calls on every task: two captures, four moves, two grips.
PROBE = """
def run(api):
    cam = CAMERA
    api.capture(cam)
    start = api.eef()["pos"]
    for dz in (0.05, 0.0, 0.05, 0.0):
        api.move([start[0], start[1], start[2] + dz])
    api.grip(0.0)
    api.grip(0.08)
    api.capture(cam)
"""


def split(episodes) -> str:
    medians = [statistics.median((e.timing or {}).get(p, 0.0) for e in episodes) for p in PARTS]
    return " ".join(f"{m:>9.3f}" for m in medians) + f" {statistics.median(e.wall_time for e in episodes):>7.3f}"


def probe_costs(sessions) -> None:
    with transaction(sessions) as session:
        runs = {}
        for task in [t for t in builtin.TASKS if backend_of(t) in available()]:  # LIBERO's: bench/libero.py
            source = PROBE.replace("CAMERA", repr(task.cameras[0]))
            version, _ = submit(session, ADMIN, builtin.cell_id(task.id, "stock", "k0"), source)
            runs[task.id] = create_dev_run(session, ADMIN, version.id, PROBE_SEEDS).id
    wait_for(sessions, list(runs.values()))
    print(f"\nper task, a probe program (2 captures, 4 moves, 2 grips) on seeds {PROBE_SEEDS}, median seconds:")
    print(f"{'task':<26} {'exit':<10} " + " ".join(f"{p:>9}" for p in PARTS) + f" {'total':>7}")
    with sessions() as session:
        for task_id, run_id in runs.items():
            episodes = session.get(Run, run_id).episodes
            print(f"{task_id:<26} {episodes[0].exit_reason:<10} {split(episodes)}")


def main() -> None:
    programs = sorted((ROOT / "examples").glob("*.py"))
    with deployment(workers=1) as sessions:
        runs = {}
        with transaction(sessions) as session:
            for path in programs:
                cell = path.read_text().splitlines()[0].removeprefix("# cell: ").strip()
                version, _ = submit(session, ADMIN, cell, path.read_text())
                runs[path.name] = (cell, create_dev_run(session, ADMIN, version.id, None).id)
        started = time.monotonic()
        wait_for(sessions, [run_id for _, run_id in runs.values()])
        elapsed = time.monotonic() - started
        print(f"{'program':<36} {'cell':<34} {'success':>9}  median wall s: " + " ".join(f"{p:>9}" for p in PARTS)
              + f" {'total':>7}")
        with sessions() as session:
            for name, (cell, run_id) in runs.items():
                episodes = session.get(Run, run_id).episodes
                wins = sum(bool(e.success) for e in episodes)
                print(f"{name:<36} {cell:<34} {wins:>4}/{len(episodes):<4}" + " " * 16 + split(episodes))
        count = len(programs) * 15
        print(f"\n{count} episodes in {elapsed:.1f} s with one worker ({count / elapsed:.1f} episodes/s)")
        probe_costs(sessions)


if __name__ == "__main__":
    main()
