"""Recording demonstrations on the rig by leader-follower teleoperation, as HDF5 in the robomimic/LIBERO
layout the distiller reads (worker/demos/hdf5.py), ready for `encore demos add FILE --task TASK`. Its command
line (server/cli/rig_record.py, which finds the task in the catalog):

    # hardware: the operator's two leader arms (their controllers' addresses, in the followers' order)
    python -m server.cli.rig_record --rig-config rig.json --task rig.cube-handover --out demo.hdf5 \\
        --leaders 192.168.1.12,192.168.1.13 --seconds 40 -n 5
    # the simulated rig (python -m worker.rig.simulator --rig /tmp/rig): a scripted leader
    python -m server.cli.rig_record --rig-config /tmp/rig/rig.json --task rig.cube-handover --out demo.hdf5 --scripted

The followers are the rig's arms through the rig backend (worker/backends/rig.py): its drivers, its camera
source, its lock (no episode runs on the rig meanwhile) and its conversions, so each step's signals are
what the API reports: obs/robot{i}_eef_pos and robot{i}_eef_quat ((w, x, y, z)), both in robot0's base
frame as api.eef() gives them, robot{i}_gripper_qpos (the jaw width w as [w/2, -w/2], as the backend's
observation writes it), robot{i}_joint_pos; and every camera's frame through the camera source:
<cam>_image (upright, as api.capture() returns it) and <cam>_depth (metres, aligned to the colour image).
Each demo group keeps each camera's K and T_base_cam (attribute `cameras`), the rig's name and controller
versions.

Before the first step the followers are brought to the leaders' pose over `approach_s`. Then at each step
(the backend's control period, 50 ms) the signals are read, the leaders' command is sent to the followers
at once (as Trossen's teleoperation example does) and recorded as the step's action: per arm the six joint
positions (rad) and the jaw width (m), 14 numbers (the jaw last, as the distiller expects). A follower's
tool leaving the calibration file's workspace box, or a controller fault, halts both followers and ends
the recording with an error; nothing is written then.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from worker.backends.base import EpisodeEnded
from worker.backends.rig import CONTROL_PERIOD, RigBackend
from worker.demos import hdf5
from worker.distill.producers import RIG_RECORDER
from worker.rig import config as rig_config
from worker.rig.arm import ArmFault
from worker.rig.leaders import Leader

APPROACH_S = 2.0  # the followers brought to the leaders' pose before recording
SETTLE_S = 0.3


class RecordingFailed(RuntimeError):
    """The recording stopped (a fault, a tool outside the workspace): the followers were halted."""


class Recorder:
    """The rig's followers and cameras, recording what a leader commands."""

    def __init__(self, config: rig_config.RigConfig, env_name: str):
        self.config = config
        self.cameras = [camera.name for camera in config.cameras]
        self.backend = RigBackend(env_name, 0, horizon=1 << 30, cameras=self.cameras, scene={}, config=config)
        self.calibration: dict[str, dict] = {}  # each camera's K and T_base_cam, from its first frame

    def demonstrate(self, leader: Leader, approach_s: float = APPROACH_S, seed: int = 0) -> hdf5.Episode:
        episode = hdf5.Episode(model_file="", seed=seed)
        try:
            self._approach(leader, approach_s)
            late = self._follow(leader, episode)
        except EpisodeEnded as ended:  # a controller fault read by the backend, which has halted both arms
            raise RecordingFailed(f"the recording stopped: {ended.detail}") from None
        except ArmFault as fault:  # one that a command met
            self.backend.halt()
            raise RecordingFailed(f"the recording stopped: {fault}") from None
        except BaseException:
            self.backend.halt()
            raise
        if len(episode) < 2:
            raise RecordingFailed("the leader gave fewer than two steps")
        episode.attrs = {"cameras": json.dumps(self.calibration), "rig": self.config.name, "late_steps": late,
                         "versions": json.dumps(self.backend.versions())}
        return episode

    def _approach(self, leader: Leader, seconds: float) -> None:
        first = leader.command(0.0)
        if first is None:
            raise RecordingFailed("the leader gave no command")
        self._send(first, seconds)
        time.sleep(seconds + SETTLE_S)

    def _follow(self, leader: Leader, episode: hdf5.Episode) -> int:
        """Each step's signals and command, until the leader is done; returns how many steps were late."""
        started = next_tick = time.monotonic()
        late = 0
        while (command := leader.command(time.monotonic() - started)) is not None:
            obs = self._observe()
            self._send(command, 0.0)
            episode.add(action=np.concatenate([np.append(joints, jaw) for joints, jaw in command]), state=None,
                        reward=0.0, obs=obs)
            next_tick += CONTROL_PERIOD
            if time.monotonic() > next_tick:
                late += 1
                next_tick = time.monotonic()
            time.sleep(max(next_tick - time.monotonic(), 0.0))
        return late

    def _observe(self) -> dict[str, np.ndarray]:
        obs = self.backend.robot_observation()
        low, high = np.asarray(self.config.safety.workspace_min), np.asarray(self.config.safety.workspace_max)
        for i, arm in enumerate(self.backend.arms):
            pos = obs[f"robot{i}_eef_pos"]
            if np.any(pos < low) or np.any(pos > high):
                self.backend.halt()
                raise RecordingFailed(f"{arm}'s tool left the rig's workspace at {np.round(pos, 3).tolist()} "
                                      f"(robot0's base frame, m): both followers halted")
        for cam in self.cameras:
            frame = self.backend.capture(cam)
            obs[f"{cam}_image"], obs[f"{cam}_depth"] = frame["rgb"], frame["depth"].astype(np.float32)
            if cam not in self.calibration:
                self.calibration[cam] = {"K": frame["K"].tolist(), "T_base_cam": frame["T_base_cam"].tolist()}
        return obs

    def _send(self, command, seconds: float) -> None:
        if len(command) != len(self.backend.units):
            raise RecordingFailed(f"the leader commands {len(command)} arms; the rig has {len(self.backend.units)}")
        max_jaw = self.config.safety.max_jaw_m
        for unit, (joints, jaw) in zip(self.backend.units, command):
            unit.start_joints(joints, seconds)
            unit.start_jaw(float(np.clip(jaw, 0.0, max_jaw)), seconds)

    def close(self) -> None:
        self.backend.close()


def record(config: rig_config.RigConfig, env_name: str, instruction: str, leaders, path: Path, *,
           approach_s: float = APPROACH_S, between=None) -> list[hdf5.Episode]:
    """One demonstration per leader of `leaders` (an iterable: each is started, followed, closed), written
    to `path` once all are recorded. `between(n)` runs before the n-th (the operator resets the scene)."""
    recorder = Recorder(config, env_name)
    episodes = []
    try:
        for index, leader in enumerate(leaders):
            if between is not None:
                between(index)
            leader.start()
            try:
                episodes.append(recorder.demonstrate(leader, approach_s, seed=index))
            finally:
                leader.close()
    finally:
        recorder.close()
    hdf5.write(path, backend="rig", env_name=env_name, instruction=instruction, episodes=episodes,
               env_kwargs={"control_freq": 1.0 / CONTROL_PERIOD, "cameras": recorder.cameras, "rig": config.name},
               image_convention="opencv", recorder=RIG_RECORDER)
    return episodes
