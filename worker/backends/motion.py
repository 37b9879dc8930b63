"""Geometry for Cartesian motion, shared by the arms that ramp their commanded pose towards a target."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def target_point(xyz) -> np.ndarray:
    point = np.asarray(xyz, dtype=float)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"a target is three finite numbers (x, y, z in metres), got {xyz!r}")
    return point


def angle_between(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """The rotation angle between two rotation matrices, in radians."""
    return float(np.arccos(np.clip((np.trace(Ra @ Rb.T) - 1) / 2, -1.0, 1.0)))


def step_toward(current: np.ndarray, goal: np.ndarray, step: float) -> np.ndarray:
    gap = goal - current
    distance = float(np.linalg.norm(gap))
    return goal.copy() if distance <= step else current + gap * (step / distance)


def clip_norm(vector: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    return vector if norm <= limit else vector * (limit / norm)


def turn_toward(current: np.ndarray, goal: np.ndarray, step: float) -> np.ndarray:
    turn = Rotation.from_matrix(goal @ current.T).as_rotvec()
    angle = float(np.linalg.norm(turn))
    return goal.copy() if angle <= step else Rotation.from_rotvec(turn * (step / angle)).as_matrix() @ current
