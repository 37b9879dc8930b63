"""move() stops as soon as it stops making progress (worker/backends/motion.py PROGRESS_RULE), on every
backend that ramps towards a target, and keeps going while it gets closer."""

import numpy as np
import pytest

from worker.backends import available, make_backend
from worker.backends.motion import SETTLE_STEPS, STALL_GAIN_M, STALL_STEPS, Progress


def steps_until_stalled(distances, angles=None) -> int | None:
    progress = Progress()
    for step, distance in enumerate(distances):
        if progress.stalled(distance, 0.0 if angles is None else angles[step]):
            return step
    return None


def test_a_move_that_stops_getting_closer_stalls_after_the_window():
    plateau = [0.30, 0.25, 0.20, 0.18] + [0.1795] * 20  # blocked 18 cm short, creeping by 0.1 mm a step
    assert steps_until_stalled(plateau) == 3 + STALL_STEPS


def test_a_move_still_getting_closer_never_stalls():
    assert steps_until_stalled(list(np.linspace(0.3, 0.011, 40))) is None  # 7 mm a step
    assert steps_until_stalled([0.02 - 0.0004 * i for i in range(20)]) is None  # 2 mm per 5 steps


def test_the_last_millimetres_get_a_longer_window_and_a_turn_counts_as_progress():
    settling = [0.02, 0.012, 0.008] + [0.0079] * 30
    assert steps_until_stalled(settling) == 2 + SETTLE_STEPS
    turning = [0.05] * 10
    assert steps_until_stalled(turning, angles=[0.5 - 0.05 * i for i in range(10)]) is None


CASES = [("metaworld", "door-open-v3", [0.0, 0.6, -0.5], lambda b: b.env.tcp_center),  # under the table
         ("robosuite", "Lift", [1.2, 0.0, 1.0], lambda b: b.eef()["pos"])]  # out of the Panda's reach


@pytest.mark.parametrize("backend_name, env_name, target, hand", CASES, ids=[c[0] for c in CASES])
def test_an_unreachable_target_ends_the_move_once_it_makes_no_progress(backend_name, env_name, target, hand):
    if backend_name not in available():
        pytest.skip(f"the {backend_name} backend is not installed here")
    backend = make_backend(backend_name, env_name, 51, horizon=500, cameras=[], scene={})
    try:
        distances = []
        backend.step_hook = lambda b: distances.append(float(np.linalg.norm(np.asarray(target) - hand(b))))
        residual = backend.move(target)
    finally:
        backend.close()
    assert residual > 0.02
    best = np.minimum.accumulate(distances)
    last_gain = max(i for i in range(STALL_STEPS, len(best)) if best[i - STALL_STEPS] - best[i] >= STALL_GAIN_M)
    assert len(distances) <= last_gain + STALL_STEPS + 2, distances  # no creeping on past the rule
