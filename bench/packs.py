"""Time to distill a 3-demonstration file into packs (all three variants, through the ingest job's
pipeline, worker/ingest.py), for a Meta-World and a robosuite task, from HDF5 with images, from states
and robot observations (views rendered), and from states and actions alone as robosuite's collection
tools write them (views rendered and each arm's signals read back from the replayed states).

    .venv/bin/python bench/packs.py
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import h5py

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from server.catalog.builtin import backend_of, task_by_id  # noqa: E402
from worker.demos.record import record  # noqa: E402
from worker.ingest import distill_file  # noqa: E402

TASKS = ["mw.pick-place", "rs.lift"]


def strip(source: Path, target: Path, *, keep_robot_obs: bool) -> None:
    shutil.copy(source, target)
    with h5py.File(target, "a") as f:
        for demo in f["data"].values():
            if not keep_robot_obs:
                del demo["obs"]
                continue
            for name in [n for n in demo["obs"] if n.endswith("_image")]:
                del demo["obs"][name]


def distill(path: Path, task_id: str) -> float:
    """The ingest job's own pipeline (worker/ingest.py), without the database."""
    task = task_by_id(task_id)
    started = time.perf_counter()
    distill_file(path, backend_of(task), task.env_name, task.intent)
    return time.perf_counter() - started


def main() -> None:
    print(f"{'task':<16} {'steps':>6} {'with images':>12} {'states+obs':>12} {'states only':>12}"
          "   (seconds for 3 demonstrations x 3 variants)")
    with tempfile.TemporaryDirectory() as tmp:
        for task_id in TASKS:
            with_images = Path(tmp) / f"{task_id}.hdf5"
            states_obs, states_only = Path(tmp) / f"{task_id}-obs.hdf5", Path(tmp) / f"{task_id}-states.hdf5"
            try:
                episodes = record(task_by_id(task_id), 3, with_images, backend=backend_of(task_by_id(task_id)))
            except (ValueError, RuntimeError) as exc:
                print(f"{task_id:<16} cannot record demonstrations here: {exc}")
                continue
            strip(with_images, states_obs, keep_robot_obs=True)
            strip(with_images, states_only, keep_robot_obs=False)
            distill(with_images, task_id)  # warm: imports, render contexts
            print(f"{task_id:<16} {sum(len(e) for e in episodes):>6} {distill(with_images, task_id):>12.2f} "
                  f"{distill(states_obs, task_id):>12.2f} {distill(states_only, task_id):>12.2f}")


if __name__ == "__main__":
    main()
