"""Selecting what decides a demonstration: gripper sign transitions, and the sharpest heading breaks
of the smoothed end-effector velocity, with the first and last step. Nothing here interprets them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SMOOTHING_STEPS = 5
HEADING_WINDOW = 5
TURN_SCORE_MIN = 0.3
MIN_GAP_STEPS = 8
MAX_BREAKS = 9
MAX_KEYFRAMES = 13
MIN_SPEED = 1e-4  # metres per step below which the heading is undefined
WIDTH_CLOSE, WIDTH_OPEN = 0.4, 0.6  # of a width command's range: below, the jaw closes; above, it opens
WIDTH_RANGE_MIN_M = 0.005


@dataclass(frozen=True)
class GripperEvent:
    t: int
    arm: str
    kind: str  # "close" or "open": which way the command's sign turned, nothing more
    command_before: float
    command_after: float


def gripper_events(actions: np.ndarray, channels: dict[str, int]) -> list[GripperEvent]:
    events = []
    for arm, channel in channels.items():
        signs = np.sign(actions[:, channel])
        for t in range(1, len(signs)):
            if signs[t] != signs[t - 1] and signs[t] != 0:
                kind = "close" if signs[t] > 0 else "open"
                events.append(GripperEvent(t, arm, kind, float(actions[t - 1, channel]), float(actions[t, channel])))
    return sorted(events, key=lambda e: (e.t, e.arm))


def width_grip_signs(widths: np.ndarray) -> np.ndarray:
    """A jaw commanded by its width (m), as the -1 open .. +1 close command gripper_events reads: closing
    once the command falls below WIDTH_CLOSE of its range in the demonstration, opening once it rises above
    WIDTH_OPEN (a hand's tremor on a leader's handle is no event); no events where it moves less than
    WIDTH_RANGE_MIN_M."""
    low, high = float(np.min(widths)), float(np.max(widths))
    if high - low < WIDTH_RANGE_MIN_M:
        return np.zeros(len(widths))
    closed_below, open_above = low + WIDTH_CLOSE * (high - low), low + WIDTH_OPEN * (high - low)
    signs, state = np.empty(len(widths)), 1.0 if widths[0] < (low + high) / 2 else -1.0
    for t, width in enumerate(widths):
        state = 1.0 if width < closed_below else -1.0 if width > open_above else state
        signs[t] = state
    return signs


def turn_scores(eef_pos: np.ndarray) -> np.ndarray:
    """0 where the smoothed motion keeps its heading, 1 where it reverses."""
    velocity = np.diff(eef_pos, axis=0, prepend=eef_pos[:1])
    kernel = np.ones(SMOOTHING_STEPS) / SMOOTHING_STEPS
    smooth = np.stack([np.convolve(velocity[:, i], kernel, mode="same") for i in range(3)], axis=1)
    scores = np.zeros(len(eef_pos))
    for t in range(HEADING_WINDOW, len(eef_pos) - HEADING_WINDOW):
        before = smooth[t - HEADING_WINDOW:t].mean(axis=0)
        after = smooth[t + 1:t + 1 + HEADING_WINDOW].mean(axis=0)
        norms = np.linalg.norm(before) * np.linalg.norm(after)
        if norms > MIN_SPEED ** 2:
            scores[t] = (1.0 - float(before @ after) / norms) / 2.0
    return scores


def keyframes(length: int, events: list[GripperEvent], eef_positions: list[np.ndarray]) -> dict[int, list[str]]:
    """Step -> why it was selected ("first", "last", "gripper", "heading")."""
    chosen: dict[int, list[str]] = {0: ["first"], length - 1: ["last"]}
    for event in events:
        chosen.setdefault(event.t, []).append("gripper")
    scores = np.max([turn_scores(p) for p in eef_positions], axis=0) if eef_positions else np.zeros(length)
    candidates = [t for t in range(1, length - 1)
                  if scores[t] > TURN_SCORE_MIN and scores[t] >= scores[t - 1] and scores[t] >= scores[t + 1]]
    breaks = 0
    for t in sorted(candidates, key=lambda t: (-scores[t], t)):  # sharpest first; ties by time
        if breaks >= MAX_BREAKS or len(chosen) >= MAX_KEYFRAMES:
            break
        if all(abs(t - other) >= MIN_GAP_STEPS for other in chosen):
            chosen[t] = ["heading"]
            breaks += 1
    return dict(sorted(chosen.items()))
