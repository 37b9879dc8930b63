"""The robot's base frame, for backends whose simulation's world frame is not it (robosuite, LIBERO):
the API speaks in base-frame poses, the simulation in world-frame ones."""

from __future__ import annotations

import numpy as np


class BaseFrame:
    """Mixed into a backend with `data` (its MjData) and `base_body` (the body the API's frame is on);
    the base's pose is read from the simulation each time."""

    base_body: str

    def _base(self) -> tuple[np.ndarray, np.ndarray]:
        body = self.data.body(self.base_body)
        return body.xpos.copy(), body.xmat.reshape(3, 3).copy()

    def _to_world(self, pos, R=None):
        t, Rb = self._base()
        return t + Rb @ np.asarray(pos, dtype=float), None if R is None else Rb @ R

    def _to_base(self, pos, R=None):
        t, Rb = self._base()
        return Rb.T @ (np.asarray(pos, dtype=float) - t), None if R is None else Rb.T @ R
