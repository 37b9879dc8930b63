"""A task's start frame per axis: the scene camera's view of the first development seed, rendered on
demand by the task's own backend in a separate process (`python -m worker.video start-frames`, so no
simulator or GL context lives in the server) and cached as a PNG under the data directory."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import threading
from dataclasses import asdict, dataclass
from pathlib import Path

from core.models.catalog import Cell, Task

ROOT = Path(__file__).resolve().parent.parent
CACHE = "start-frames"
RENDER_TIMEOUT_SECONDS = 240
_lock = threading.Lock()  # one render at a time: it is CPU-heavy, and a second asker finds the first's file


class RenderFailed(Exception):
    pass


@dataclass(frozen=True)
class FrameSpec:
    backend: str
    env_name: str
    seed: int
    scene: dict
    cameras: list
    horizon: int

    def key(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:20]


def axes(task: Task, cells: list[Cell]) -> dict[str, FrameSpec]:
    """The axes among `cells` (those the caller sees) of this task, each with what its start frame shows."""
    out: dict[str, FrameSpec] = {}
    order = {"stock": 0, "pos": 1, "task": 2}
    for cell in sorted((c for c in cells if c.task_id == task.id), key=lambda c: (order.get(c.axis, 9), c.dev_seed_lo)):
        if cell.axis not in out:
            out[cell.axis] = FrameSpec(task.suite.backend, cell.env_name or task.env_name, cell.dev_seed_lo,
                                       dict(cell.scene or {}), list(task.cameras), task.horizon)
    return out


def path_for(data_dir: Path, task_id: str, axis: str, spec: FrameSpec) -> Path:
    return Path(data_dir) / CACHE / f"{task_id}.{axis}.{spec.key()}.png"


def start_frame(data_dir: Path, task_id: str, wanted: str, specs: dict[str, FrameSpec]) -> Path:
    """The cached PNG of one axis, rendering it (and the task's other missing axes) if need be."""
    target = path_for(data_dir, task_id, wanted, specs[wanted])
    if target.exists():
        return target
    with _lock:
        if target.exists():
            return target
        requests = [{**asdict(spec), "out": str(path_for(data_dir, task_id, axis, spec))}
                    for axis, spec in specs.items() if not path_for(data_dir, task_id, axis, spec).exists()]
        environment = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
        try:
            done = subprocess.run([sys.executable, "-m", "worker.video", "start-frames"], input=json.dumps(requests),
                                  capture_output=True, text=True, timeout=RENDER_TIMEOUT_SECONDS, cwd=ROOT,
                                  env=environment)
        except subprocess.TimeoutExpired:
            raise RenderFailed(f"rendering the start frames of {task_id} took over {RENDER_TIMEOUT_SECONDS} s") from None
    if not target.exists():
        raise RenderFailed(f"could not render the start frame of {task_id} ({wanted}): {done.stderr.strip()[-500:]}")
    return target
