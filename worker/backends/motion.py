"""Geometry for Cartesian motion, shared by the arms that ramp their commanded pose towards a target."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation

# A move stops as soon as it stops making progress (blocked, or the target out of reach: from there it
# would only creep or sway): when over the last STALL_STEPS control steps its best distance to the target
# shrank by less than STALL_GAIN_M and its best angle to the target rotation by less than STALL_GAIN_RAD.
# The last millimetres come slowly (a weld's sag is learnt, a servo settles): within SETTLE_M of the
# target the window is SETTLE_STEPS and the gain SETTLE_SHARE of the distance. An arm on its way moves
# 5-50 mm a step. Within SWING_M of the target an arm that overshoots and swings back is still on its
# way: there a move stalls only once the distance itself has come to rest (changed by less than the gain
# over the window); farther out, an arm at the edge of its reach drifts and would never come to rest.
STALL_STEPS = 5
STALL_GAIN_M = 0.001
STALL_GAIN_RAD = math.radians(1.0)
SETTLE_M = 0.01
SETTLE_STEPS = 10
SETTLE_SHARE = 0.05
SWING_M = 0.05
PROGRESS_RULE = (f"move() stops at the target (within its tolerance), or as soon as it stops making progress: "
                 f"when over the last {STALL_STEPS} control steps its best distance to the target shrank by "
                 f"less than {STALL_GAIN_M * 1000:g} mm (within {SETTLE_M * 1000:g} mm of it: over the last "
                 f"{SETTLE_STEPS} steps, by less than {SETTLE_SHARE:.0%} of the distance) and its best angle to R "
                 f"by less than {math.degrees(STALL_GAIN_RAD):g} degree (within {SWING_M * 1000:g} mm, only once the hand's "
                 f"distance to the target has come to rest: an overshoot swinging back is still on its way). It "
                 f"returns the distance left (m).")


class Progress:
    """Whether a move is still getting closer (PROGRESS_RULE): fed each step's distance (and angle) to the target."""

    def __init__(self):
        self.best = (math.inf, math.inf)
        size = max(STALL_STEPS, SETTLE_STEPS) + 1
        self.history: deque[tuple[float, float]] = deque(maxlen=size)  # the best so far, step by step
        self.distances: deque[float] = deque(maxlen=size)

    def stalled(self, distance: float, angle: float = 0.0) -> bool:
        self.best = (min(self.best[0], distance), min(self.best[1], angle))
        self.history.append(self.best)
        self.distances.append(distance)
        settling = self.best[0] < SETTLE_M
        steps = SETTLE_STEPS if settling else STALL_STEPS
        if len(self.history) <= steps:
            return False
        then = self.history[-steps - 1]
        gain_m = SETTLE_SHARE * self.best[0] if settling else STALL_GAIN_M
        recent = list(self.distances)[-steps - 1:]
        at_rest = self.best[0] >= SWING_M or max(recent) - min(recent) < max(gain_m, STALL_GAIN_M)
        return then[0] - self.best[0] < gain_m and then[1] - self.best[1] < STALL_GAIN_RAD and at_rest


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
