from __future__ import annotations

import abc

import numpy as np


class EpisodeEnded(Exception):
    """Raised from inside a motion when the episode is over: success (latched) or the horizon."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class Backend(abc.ABC):
    """A simulated (or real) world behind the policy API, judged by the benchmark's own predicate.

    Subclasses step the simulator only through `_advance`, which counts steps, latches success and
    ends the episode at the horizon.
    """

    control_period: float  # seconds per control step

    def __init__(self, *, horizon: int, cameras: list[str]):
        self.horizon = horizon
        self.cameras = list(cameras)
        self.steps = 0
        self.succeeded = False

    @property
    def sim_time(self) -> float:
        return self.steps * self.control_period

    def _advance(self, step_once) -> None:
        if self.steps >= self.horizon:
            raise EpisodeEnded("horizon")
        success = step_once()
        self.steps += 1
        if success:
            self.succeeded = True
            raise EpisodeEnded("success")
        if self.steps >= self.horizon:
            raise EpisodeEnded("horizon")

    def check_camera(self, cam: str) -> None:
        if cam not in self.cameras:
            raise ValueError(f"unknown camera {cam!r}; this task has {', '.join(self.cameras)}")

    @abc.abstractmethod
    def capture(self, cam: str) -> dict: ...

    @abc.abstractmethod
    def eef(self) -> dict: ...

    @abc.abstractmethod
    def tool_rotation(self) -> np.ndarray: ...

    @abc.abstractmethod
    def gripper(self) -> dict: ...

    @abc.abstractmethod
    def move(self, xyz: list[float], R: list[list[float]] | None) -> float: ...

    @abc.abstractmethod
    def grip(self, w: float) -> float: ...

    @abc.abstractmethod
    def versions(self) -> dict: ...

    def close(self) -> None:
        """Release renderers and simulator memory."""
