"""The simulated worlds a worker keeps built between episodes, one per task configuration.

Building a world is most of an episode's setup (Meta-World ~0.5 s, a robosuite scene 1-3 s: the MJCF
is generated and compiled, the robots and controllers loaded). A backend that is `resettable` is built
once per (backend, task, scene, cameras) in a worker and then reset to each episode's seed, which puts
it in the very state, random streams included, that a fresh build for that seed starts from: the same
program on the same seed gives the same trajectory on a warm world as on a new one (tests/test_worlds.py).
A backend that cannot be reset so (its model itself is drawn from the seed) is built for every episode.
"""

from __future__ import annotations

import json
import logging
from collections import OrderedDict

from worker.backends import Backend, make_backend

log = logging.getLogger("encore.worlds")
MAX_WORLDS = 3  # a worker switches between a few tasks; each world holds its model, data and renderers


def world_key(backend: str, env_name: str, scene: dict, cameras: list[str]) -> tuple:
    return backend, env_name, json.dumps(scene, sort_keys=True), tuple(cameras)


class Worlds:
    """Hands out a world for one episode at a time (`take`) and keeps it for the next (`give_back`)."""

    def __init__(self, capacity: int = MAX_WORLDS):
        self.capacity = capacity
        self._idle: OrderedDict[tuple, Backend] = OrderedDict()

    def take(self, backend: str, env_name: str, seed: int, *, horizon: int, cameras: list[str],
             scene: dict) -> tuple[Backend, bool]:
        """A world in `seed`'s start state, and whether it was warm (reset, not built)."""
        world = self._idle.pop(world_key(backend, env_name, scene, cameras), None)
        if world is not None:
            try:
                world.reset(seed, horizon)
                return world, True
            except Exception:  # a world that cannot be reset is not trusted for another episode
                log.exception("a warm %s %s world failed to reset; building a new one", backend, env_name)
                _close(world)
        return make_backend(backend, env_name, seed, horizon=horizon, cameras=cameras, scene=scene), False

    def give_back(self, world: Backend, key: tuple, reusable: bool = True) -> None:
        """Keep `world` for the next episode of its configuration, or close it. `reusable` is False when its
        episode failed in the worker (the world may be in a state no reset is known to repair)."""
        world.step_hook = world.observer = None
        if not (reusable and world.resettable):
            _close(world)
            return
        previous = self._idle.pop(key, None)
        if previous is not None:
            _close(previous)
        self._idle[key] = world
        while len(self._idle) > self.capacity:
            _close(self._idle.popitem(last=False)[1])

    def close(self) -> None:
        while self._idle:
            _close(self._idle.popitem()[1])


def _close(world: Backend) -> None:
    try:
        world.close()
    except Exception:
        log.exception("closing a world failed")
