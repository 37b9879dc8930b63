"""Simulator backends. Each serves the same API with the same names, units and frames."""

from __future__ import annotations

from worker.backends.base import Backend, EpisodeEnded


def make_backend(backend: str, env_name: str, seed: int, *, horizon: int, cameras: list[str], scene: dict) -> Backend:
    if backend == "metaworld":
        from worker.backends.metaworld import MetaWorldBackend

        return MetaWorldBackend(env_name, seed, horizon=horizon, cameras=cameras, scene=scene)
    if backend == "robosuite":
        from worker.backends.robosuite import RobosuiteBackend

        return RobosuiteBackend(env_name, seed, horizon=horizon, cameras=cameras, scene=scene)
    raise ValueError(f"unknown backend {backend!r}")


__all__ = ["Backend", "EpisodeEnded", "make_backend"]
