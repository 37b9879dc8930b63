"""Replaying recorded states on the task's own backend, for demonstrations that carry states but no
images (views are drawn) or no robot observations (each arm's signals are read back from the sim)."""

from __future__ import annotations

import numpy as np

from worker.distill.pack import StateReplay
from worker.distill.reader import ArmSignals, Demo, arm_signals


def needs_replay(demo: Demo) -> bool:
    return not demo.images or not demo.arms


class StateRenderer(StateReplay):
    def __init__(self, backend: str, env_name: str, cameras: list[str] | None = None, size: int = 128):
        from worker.backends import descriptor, make_backend

        self.backend_name = backend
        self.cameras = cameras or list(descriptor(backend).demo_cameras)
        self.size = size
        self.backend = make_backend(backend, env_name, 0, horizon=1, cameras=self.cameras, scene={})

    def views(self, demo: Demo, steps: list[int]) -> dict[int, dict[str, np.ndarray]]:
        states = _states(demo)
        return {t: self.backend.render_state(states[t], self.cameras, self.size, model_file=demo.model_file)
                for t in steps}

    def arm_signals(self, demo: Demo) -> dict[str, ArmSignals]:
        readings = []
        for state in _states(demo):
            self.backend.load_state(state, demo.model_file)
            readings.append(self.backend.robot_observation())
        obs = {key: np.stack([r[key] for r in readings]) for key in readings[0]}
        return arm_signals(obs, demo.length, self.backend_name)

    def close(self) -> None:
        self.backend.close()


def _states(demo: Demo) -> np.ndarray:
    if demo.states is None:
        raise ValueError(f"{demo.key} has neither images nor states")
    if len(demo.states) != demo.length:
        raise ValueError(f"{demo.key} has {len(demo.states)} states for {demo.length} actions")
    return demo.states
