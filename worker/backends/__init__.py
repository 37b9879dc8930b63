"""Simulator (and robot) backends. Each serves the same API with the same names, units and frames.

A backend is a module of this package that defines a `DESCRIPTOR` (worker/backends/descriptor.py). The
registry finds them by looking, so that a worker environment runs exactly the backends whose
dependencies it has installed: a module that cannot be imported here is a backend this worker lacks.
"""

from __future__ import annotations

import importlib
import logging
import pkgutil
from functools import cache

from worker.backends.base import Backend, EpisodeEnded
from worker.backends.descriptor import Descriptor

log = logging.getLogger("encore.backends")
HELPERS = frozenset({"base", "cameras", "descriptor", "motion", "render"})  # modules of this package that are not backends


@cache
def available() -> dict[str, Descriptor]:
    """The backends this environment can run, by name."""
    found = {}
    for module in pkgutil.iter_modules(__path__):
        if module.name in HELPERS:
            continue
        try:
            descriptor = importlib.import_module(f"{__name__}.{module.name}").DESCRIPTOR
        except Exception as exc:  # its simulator is not installed in this environment
            log.info("backend %s unavailable here: %s", module.name, exc)
            continue
        found[descriptor.name] = descriptor
    return found


def descriptor(name: str) -> Descriptor:
    backends = available()
    if name not in backends:
        raise ValueError(f"unknown backend {name!r}; this environment has {', '.join(sorted(backends)) or 'none'}")
    return backends[name]


def by_env_type(env_type: object) -> Descriptor | None:
    return next((d for d in available().values() if d.env_type == env_type), None)


def make_backend(backend: str, env_name: str, seed: int, *, horizon: int, cameras: list[str], scene: dict) -> Backend:
    return descriptor(backend).backend_class()(env_name, seed, horizon=horizon, cameras=cameras, scene=scene)


__all__ = ["Backend", "Descriptor", "EpisodeEnded", "available", "by_env_type", "descriptor", "make_backend"]
