"""The reference programs in examples/ on their cells' whole development band, through a real worker
process and the database, with each task's median episode wall time split by where it went.

    .venv/bin/python bench/examples.py
"""

from __future__ import annotations

import statistics
import time

from _service import ADMIN, ROOT, deployment, wait_for

from server.database import transaction
from server.programs.service import submit
from server.runs.models import Run
from server.runs.service import create_dev_run

PARTS = ("setup", "physics", "rendering", "program", "harness")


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
                medians = [statistics.median(e.timing[p] for e in episodes) for p in PARTS]
                total = statistics.median(e.wall_time for e in episodes)
                print(f"{name:<36} {cell:<34} {wins:>4}/{len(episodes):<4}" + " " * 16
                      + " ".join(f"{m:>9.3f}" for m in medians) + f" {total:>7.3f}")
    count = sum(len(r) for r in [programs]) * 15
    print(f"\n{count} episodes in {elapsed:.1f} s with one worker ({count / elapsed:.1f} episodes/s)")


if __name__ == "__main__":
    main()
