"""A task's start frame per axis: the scene camera's view of the first development seed. A worker with
the task's backend renders them (a start_frames job, worker/start_frames.py), so no simulator or GL
context lives in the server, and they are cached as PNGs under the data directory; until a task's are
there, the dashboard shows a placeholder and queues the job (once per task while one is pending)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from core.blobs import start_frame_path
from core.models.catalog import Cell, Task

PLACEHOLDER = ('<svg xmlns="http://www.w3.org/2000/svg" width="256" height="256" viewBox="0 0 256 256">'
               '<rect width="256" height="256" fill="#eef0f3"/><text x="128" y="132" font-family="sans-serif" '
               'font-size="15" fill="#69707a" text-anchor="middle">rendering in a worker…</text></svg>')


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
    """The axes among `cells` (those the caller sees) of this task, each with what its start frame shows. A
    task judged by a person (the rig) has none: no renderer draws its scene, an operator arranges it."""
    out: dict[str, FrameSpec] = {}
    if task.judge == "human":
        return out
    order = {"stock": 0, "pos": 1, "task": 2}
    for cell in sorted((c for c in cells if c.task_id == task.id), key=lambda c: (order.get(c.axis, 9), c.dev_seed_lo)):
        if cell.axis not in out:
            out[cell.axis] = FrameSpec(task.suite.backend, cell.env_name or task.env_name, cell.dev_seed_lo,
                                       dict(cell.scene or {}), list(task.cameras), task.horizon)
    return out


def name_of(task_id: str, axis: str, spec: FrameSpec) -> str:
    return f"{task_id}.{axis}.{spec.key()}.png"


def cached(data_dir: Path, task_id: str, axis: str, spec: FrameSpec) -> Path | None:
    path = start_frame_path(data_dir, name_of(task_id, axis, spec))
    return path if path.exists() else None


def missing(data_dir: Path, task_id: str, specs: dict[str, FrameSpec]) -> list[dict]:
    """What a start_frames job renders for this task: every axis whose frame is not cached yet."""
    return [{**asdict(spec), "name": name_of(task_id, axis, spec)} for axis, spec in specs.items()
            if cached(data_dir, task_id, axis, spec) is None]
