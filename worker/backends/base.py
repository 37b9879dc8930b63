from __future__ import annotations

import abc
import functools
import time
from importlib.metadata import version
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from worker.backends.descriptor import Descriptor


_version = functools.cache(version)  # read from the installed metadata once per process, not per episode


class EpisodeEnded(Exception):
    """Raised from inside a motion when the episode is over: the horizon (or, for a demonstrator that
    asked for it with `stop_on_success`, the predicate holding)."""

    def __init__(self, reason: str, detail: str | None = None):
        super().__init__(reason)
        self.reason = reason
        self.detail = detail  # what the episode's error says (a rig's arm fault, say)


class Backend(abc.ABC):
    """A simulated (or real) world behind the policy API, judged by the benchmark's own predicate.

    Units are metres, seconds and radians; poses are in the robot base frame. Subclasses step the
    simulator only through `_advance`, which counts steps, latches success and ends the episode at
    the horizon. An episode never ends because the predicate held: a program that saw its run cut
    short would learn its outcome, so policy episodes run on until the program returns (or a limit). `capture` also returns a segmentation (never sent to the program) for the oracle
    perception: `segmentation` holds per-pixel codes and `labels` maps each code to its names.
    """

    descriptor: "Descriptor"  # the backend's facts (worker/backends/descriptor.py)
    control_period: float  # seconds per control step
    arms: tuple[str, ...] = ("right",)

    resettable = False  # reset(seed) starts a new episode on this world as a fresh build for the seed would

    def __init__(self, *, horizon: int, cameras: list[str]):
        self.cameras = list(cameras)
        self._new_episode(horizon)
        self.stop_on_success = False  # demonstrators only: end the recording once the task is done
        self.observer = None  # called with each control step's action before it is applied (demonstrators)
        self.step_hook = None  # called with the backend after each control step (the episode's video)
        self.watchdog = None  # () -> a reason to end the episode now, or None (set by the episode runner)

    def _new_episode(self, horizon: int) -> None:
        self.horizon = horizon
        self.steps = 0
        self.succeeded = False
        self.physics_seconds = 0.0

    def reset(self, seed: int, horizon: int) -> None:
        """Put this world in the start state of `seed`, exactly as building it anew for that seed would
        (same state, same random streams onwards), without rebuilding it; only where `resettable`."""
        raise NotImplementedError(f"{type(self).__name__} is rebuilt for every episode")

    @property
    def sim_time(self) -> float:
        return self.steps * self.control_period

    def _advance(self, step_once) -> None:
        if self.steps >= self.horizon:
            raise EpisodeEnded("horizon")
        started = time.perf_counter()
        success = step_once()
        self.physics_seconds += time.perf_counter() - started
        self.steps += 1
        if self.step_hook is not None:
            self.step_hook(self)
        if success:
            self.succeeded = True
            if self.stop_on_success:
                raise EpisodeEnded("success")
        if self.steps >= self.horizon:
            raise EpisodeEnded("horizon")

    def _before_step(self, action: np.ndarray) -> None:
        if self.observer is not None:
            self.observer(action)

    def check_camera(self, cam: str) -> None:
        if cam not in self.cameras:
            raise ValueError(f"unknown camera {cam!r}; this task has {', '.join(self.cameras)}")

    def arm_index(self, arm: int | str | None) -> int:
        if arm is None:
            return 0
        if isinstance(arm, int) and 0 <= arm < len(self.arms):
            return arm
        if isinstance(arm, str) and arm in self.arms:
            return self.arms.index(arm)
        raise ValueError(f"unknown arm {arm!r}; this robot has {', '.join(self.arms)} (or 0..{len(self.arms) - 1})")

    @abc.abstractmethod
    def capture(self, cam: str) -> dict: ...

    @abc.abstractmethod
    def eef(self, arm=None) -> dict: ...

    @abc.abstractmethod
    def tool_rotation(self, arm=None) -> np.ndarray: ...

    @abc.abstractmethod
    def gripper(self, arm=None) -> dict: ...

    @abc.abstractmethod
    def move(self, xyz, R=None, arm=None) -> float: ...

    def move_path(self, pts, R=None, arm=None) -> float:
        residual = 0.0
        for point in pts:
            residual = self.move(point, R, arm)
        return residual

    @abc.abstractmethod
    def grip(self, w: float, arm=None) -> float: ...

    @abc.abstractmethod
    def act(self, action: list[float]) -> None: ...

    # --- recorded states (demonstrations without images or robot observations) -------------------
    def load_state(self, state: np.ndarray, model_file: str | None = None) -> None:
        """Put the simulator in a recorded flat state (time, qpos, qvel), kinematics up to date."""
        raise NotImplementedError(f"{type(self).__name__} cannot load recorded states")

    def render_state(self, state: np.ndarray, cameras: list[str], size: int, model_file: str | None = None) -> dict:
        """RGB views {camera: image} of a recorded flat simulator state."""
        raise NotImplementedError(f"{type(self).__name__} cannot render recorded states")

    def robot_observation(self) -> dict[str, np.ndarray]:
        """The robot's own signals now, under robomimic's observation keys (robot{i}_eef_pos, _eef_quat,
        _gripper_qpos, _joint_pos): what a demonstration records, in the same frames the API uses."""
        raise NotImplementedError(f"{type(self).__name__} cannot report robot observations")

    def versions(self) -> dict:
        """The versions of what changes this backend's results (recorded with every result)."""
        return {package: _version(package) for package in self.descriptor.packages}

    def close(self) -> None:
        """Release renderers and simulator memory."""
