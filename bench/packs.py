"""Time to distill a 3-demonstration file into packs (all three variants, like an upload does), for a
Meta-World and a robosuite task, from HDF5 with images and from states only (views rendered).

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

from worker.demos.record import backend_of, record, task_by_id  # noqa: E402
from worker.distill.pack import VARIANTS, build  # noqa: E402
from worker.distill.reader import read  # noqa: E402
from worker.distill.render import StateRenderer  # noqa: E402

TASKS = ["mw.pick-place", "rs.lift"]


def strip_images(source: Path, target: Path) -> None:
    shutil.copy(source, target)
    with h5py.File(target, "a") as f:
        for demo in f["data"].values():
            for name in [n for n in demo["obs"] if n.endswith("_image")]:
                del demo["obs"][name]


def distill(path: Path, task_id: str) -> float:
    task = task_by_id(task_id)
    started = time.perf_counter()
    demo_file = read(path, backend=backend_of(task))
    renderer = None if all(d.images for d in demo_file.demos) else StateRenderer(backend_of(task), task.env_name)
    try:
        for demo in demo_file.demos:
            for variant in VARIANTS:
                build(demo_file, demo, intent=task.intent, variant=variant, renderer=renderer)
    finally:
        if renderer is not None:
            renderer.close()
    return time.perf_counter() - started


def main() -> None:
    print(f"{'task':<16} {'steps':>6} {'with images':>12} {'states only':>12}   (seconds for 3 demonstrations x 3 variants)")
    with tempfile.TemporaryDirectory() as tmp:
        for task_id in TASKS:
            with_images, states_only = Path(tmp) / f"{task_id}.hdf5", Path(tmp) / f"{task_id}-states.hdf5"
            try:
                episodes = record(task_id, 3, with_images)
            except (ValueError, RuntimeError) as exc:
                print(f"{task_id:<16} cannot record demonstrations here: {exc}")
                continue
            strip_images(with_images, states_only)
            distill(with_images, task_id)  # warm: imports, render contexts
            print(f"{task_id:<16} {sum(len(e) for e in episodes):>6} {distill(with_images, task_id):>12.2f} "
                  f"{distill(states_only, task_id):>12.2f}")


if __name__ == "__main__":
    main()
