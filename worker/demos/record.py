"""`encore demos record TASK -n N -o FILE`: scripted demonstrations of a built-in task, as HDF5."""

from __future__ import annotations

from pathlib import Path

from server.catalog import builtin
from worker.backends import descriptor
from worker.demos import hdf5

DEMO_SEEDS_FROM = 1000  # far from the development (51-65) and sealed (1-50) bands


def task_by_id(task_id: str) -> builtin.TaskDef:
    for task in builtin.TASKS:
        if task.id == task_id:
            return task
    raise ValueError(f"unknown task {task_id!r}; built-in tasks: {', '.join(t.id for t in builtin.TASKS)}")


def backend_of(task: builtin.TaskDef) -> str:
    return next(s.backend for s in builtin.SUITES if s.id == task.suite_id)


def demo_cameras(task: builtin.TaskDef) -> list[str]:
    """The views a demonstration of the task records: its backend's, or the task's own where it has more arms."""
    return descriptor(backend_of(task)).cameras_for_demos(task.env_name)


def record(task_id: str, count: int, path: Path, *, first_seed: int = DEMO_SEEDS_FROM, image_size: int = 128,
           max_attempts: int = 3) -> list[hdf5.Episode]:
    """Record `count` successful demonstrations (skipping seeds the demonstrator fails on)."""
    task = task_by_id(task_id)
    backend = backend_of(task)
    demonstrate = descriptor(backend).demonstrate()
    cameras = demo_cameras(task)
    episodes, seed = [], first_seed
    while len(episodes) < count and seed < first_seed + count * max_attempts:
        episode = demonstrate(task.env_name, seed, cameras=cameras, image_size=image_size, max_steps=task.horizon)
        if episode.success:
            episodes.append(episode)
        seed += 1
    if len(episodes) < count:
        raise RuntimeError(f"the demonstrator succeeded on only {len(episodes)} of {seed - first_seed} seeds")
    hdf5.write(path, backend=backend, env_name=task.env_name, env_kwargs={"cameras": cameras, "image_size": image_size},
               instruction=task.intent, episodes=episodes)
    return episodes
