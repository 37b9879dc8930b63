"""Views for demonstrations that carry states but no images, drawn by the task's own backend."""

from __future__ import annotations

import numpy as np

from worker.distill.pack import RenderViews
from worker.distill.reader import Demo

DEFAULT_CAMERAS = {"metaworld": ["corner", "topview", "gripperPOV"], "robosuite": ["agentview", "robot0_eye_in_hand"]}


class StateRenderer(RenderViews):
    def __init__(self, backend: str, env_name: str, cameras: list[str] | None = None, size: int = 128):
        from worker.backends import make_backend

        self.cameras = cameras or DEFAULT_CAMERAS[backend]
        self.size = size
        self.backend = make_backend(backend, env_name, 0, horizon=1, cameras=self.cameras, scene={})

    def views(self, demo: Demo, steps: list[int]) -> dict[int, dict[str, np.ndarray]]:
        if demo.states is None:
            raise ValueError(f"{demo.key} has neither images nor states")
        return {t: self.backend.render_state(demo.states[t], self.cameras, self.size,
                                             model_file=demo.model_file) for t in steps}

    def close(self) -> None:
        self.backend.close()
