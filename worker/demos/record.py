"""Scripted demonstrations of a task, as HDF5 (`encore demos record TASK -n N -o FILE`)."""

from __future__ import annotations

from pathlib import Path

from worker.backends import descriptor
from worker.demos import hdf5

DEMO_SEEDS_FROM = 1000  # far from the development (51-65) and sealed (1-50) bands


def record(task, count: int, path: Path, *, backend: str, first_seed: int = DEMO_SEEDS_FROM, image_size: int = 128,
           max_attempts: int = 3) -> list[hdf5.Episode]:
    """Record `count` successful demonstrations of `task` (its env_name, intent and horizon) on `backend`,
    skipping seeds the demonstrator fails on."""
    described = descriptor(backend)
    demonstrate = described.demonstrate()
    cameras = described.cameras_for_demos(task.env_name)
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
