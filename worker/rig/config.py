"""The rig's calibration file: which controller each arm is, where each arm's base and each camera stand,
and the safety limits every motion is checked against. The operator writes it (README: "Wiring a rig");
the worker reads it from ENCORE_RIG_CONFIG.

Frames: every pose is in robot0's base frame (x forward from robot0, y to its left, z up), as on
TwoArmHandover. `base` gives each arm's base in that frame (robot0's is the identity), `T_base_cam`
each camera's optical frame (OpenCV axes: x right, y down, z forward) in it. A pose is either a 4x4
matrix or {"xyz": [m, m, m], "rpy": [rad, rad, rad]} (roll, pitch, yaw about fixed x, y, z).

    {"name": "bench-1",
     "arms": [{"name": "robot0", "ip": "192.168.1.2"},
              {"name": "robot1", "ip": "192.168.1.3", "base": {"xyz": [0, -0.6, 0], "rpy": [0, 0, 0]}}],
     "cameras": [{"name": "cam_high", "serial": "130322270000", "T_base_cam": {...}}, ...],
     "camera_source": "realsense",
     "safety": {"workspace_min": [-0.1, -0.8, 0.02], "workspace_max": [0.6, 0.2, 0.6], "max_speed_m_s": 0.25}}
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ENV_VAR = "ENCORE_RIG_CONFIG"
CAMERA_SOURCES = ("realsense", "simulated")
JAW_OPEN_M = 0.088  # WidowX AI: each carriage travels 0..44 mm


@dataclass(frozen=True)
class SafetyLimits:
    """Checked on the trusted side before anything is sent to a controller (the driver's own joint
    limits and trajectory check come on top)."""

    workspace_min: tuple[float, float, float] = (-0.15, -0.85, 0.01)  # robot0's base frame, metres
    workspace_max: tuple[float, float, float] = (0.65, 0.25, 0.60)
    max_speed_m_s: float = 0.25  # straight-line tool speed a motion is timed for
    max_turn_rad_s: float = 1.0
    min_motion_s: float = 0.3
    max_jaw_m: float = JAW_OPEN_M
    grip_seconds: float = 0.6  # time the jaw is given to reach its target (it stops early on an object)
    max_jaw_effort_n: float = 100.0  # what the gripper() effort is reported relative to
    settle_seconds: float = 0.5  # after a motion's timed end, for the tool to come within tolerance
    position_tolerance_m: float = 0.003
    trajectory_check_samples: int = 50  # the driver checks this many points of each motion for IK first

    def act_step_m(self, period: float) -> float:
        """The most one act() tick of `period` seconds may move a tool: twice what the speed limit allows."""
        return self.max_speed_m_s * period * 2


@dataclass(frozen=True)
class ArmConfig:
    name: str
    ip: str
    base: np.ndarray  # 4x4, this arm's base in robot0's base frame
    connect_timeout_s: float = 5.0


@dataclass(frozen=True)
class CameraConfig:
    name: str
    T_base_cam: np.ndarray  # 4x4, the optical frame in robot0's base frame
    serial: str | None = None  # RealSense serial number
    width: int = 640
    height: int = 480
    fps: int = 30


@dataclass(frozen=True)
class RigConfig:
    name: str
    arms: tuple[ArmConfig, ...]
    cameras: tuple[CameraConfig, ...]
    camera_source: str = "realsense"
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    scene: dict = field(default_factory=dict)  # the simulated camera source's objects
    lock_dir: str = "/tmp"  # where the one-episode-at-a-time lock of this rig lives
    lock_wait_s: float = 900.0  # how long an episode waits for the rig to be free

    def camera(self, name: str) -> CameraConfig:
        for camera in self.cameras:
            if camera.name == name:
                return camera
        raise ValueError(f"unknown camera {name!r}; this rig has {', '.join(c.name for c in self.cameras)}")


class ConfigError(ValueError):
    """The calibration file is missing or wrong (the message says what and where)."""


def pose_matrix(value, where: str) -> np.ndarray:
    if isinstance(value, dict):
        unknown = set(value) - {"xyz", "rpy"}
        if unknown:
            raise ConfigError(f"{where}: unknown keys {sorted(unknown)} (a pose is xyz and rpy)")
        xyz = np.asarray(value.get("xyz", [0, 0, 0]), dtype=float)
        rpy = np.asarray(value.get("rpy", [0, 0, 0]), dtype=float)
        if xyz.shape != (3,) or rpy.shape != (3,):
            raise ConfigError(f"{where}: xyz and rpy are three numbers each")
        matrix = np.eye(4)
        matrix[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
        matrix[:3, 3] = xyz
    else:
        matrix = np.asarray(value, dtype=float)
        if matrix.shape != (4, 4):
            raise ConfigError(f"{where}: a pose is a 4x4 matrix or {{'xyz': [...], 'rpy': [...]}}")
    if not np.all(np.isfinite(matrix)):
        raise ConfigError(f"{where}: not finite")
    rotation = matrix[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4) or np.linalg.det(rotation) < 0:
        raise ConfigError(f"{where}: the rotation part is not a rotation")
    if not np.allclose(matrix[3], [0, 0, 0, 1]):
        raise ConfigError(f"{where}: the last row must be 0 0 0 1")
    return matrix


def parse(document: dict, source: str = "the rig config") -> RigConfig:
    if not isinstance(document, dict):
        raise ConfigError(f"{source}: a JSON object is expected")
    arms = []
    for i, arm in enumerate(document.get("arms") or []):
        where = f"{source}: arms[{i}]"
        if not isinstance(arm, dict) or not isinstance(arm.get("ip"), str):
            raise ConfigError(f"{where}: each arm needs an 'ip' (its controller's address)")
        base = pose_matrix(arm["base"], f"{where}.base") if "base" in arm else np.eye(4)
        arms.append(ArmConfig(str(arm.get("name", f"robot{i}")), arm["ip"], base,
                              float(arm.get("connect_timeout_s", 5.0))))
    if len(arms) != 2:
        raise ConfigError(f"{source}: the bimanual rig has two arms, not {len(arms)}")
    if not np.allclose(arms[0].base, np.eye(4)):
        raise ConfigError(f"{source}: arms[0] is robot0, whose base frame every pose is in: its base is the identity")
    cameras = []
    for i, camera in enumerate(document.get("cameras") or []):
        where = f"{source}: cameras[{i}]"
        if not isinstance(camera, dict) or not isinstance(camera.get("name"), str) or "T_base_cam" not in camera:
            raise ConfigError(f"{where}: each camera needs a 'name' and its extrinsics 'T_base_cam'")
        cameras.append(CameraConfig(camera["name"], pose_matrix(camera["T_base_cam"], f"{where}.T_base_cam"),
                                    camera.get("serial"), int(camera.get("width", 640)),
                                    int(camera.get("height", 480)), int(camera.get("fps", 30))))
    if not cameras:
        raise ConfigError(f"{source}: no cameras")
    source_kind = document.get("camera_source", "realsense")
    if source_kind not in CAMERA_SOURCES:
        raise ConfigError(f"{source}: camera_source is one of {', '.join(CAMERA_SOURCES)}, not {source_kind!r}")
    safety = document.get("safety") or {}
    known = set(SafetyLimits.__dataclass_fields__)
    if set(safety) - known:
        raise ConfigError(f"{source}: unknown safety limits {sorted(set(safety) - known)}; known: {sorted(known)}")
    limits = SafetyLimits(**{k: tuple(v) if isinstance(v, list) else v for k, v in safety.items()})
    if not np.all(np.asarray(limits.workspace_min) < np.asarray(limits.workspace_max)):
        raise ConfigError(f"{source}: safety.workspace_min must be below workspace_max on every axis")
    if not 0 < limits.max_jaw_m <= JAW_OPEN_M:
        raise ConfigError(f"{source}: safety.max_jaw_m is within (0, {JAW_OPEN_M}] m")
    return RigConfig(str(document.get("name", "rig")), tuple(arms), tuple(cameras), source_kind, limits,
                     dict(document.get("scene") or {}), str(document.get("lock_dir", "/tmp")),
                     float(document.get("lock_wait_s", 900.0)))


def load(path: str | os.PathLike | None = None) -> RigConfig:
    path = path or os.environ.get(ENV_VAR)
    if not path:
        raise ConfigError(f"no rig configured: set {ENV_VAR} to the rig's calibration file")
    try:
        document = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"the rig config {path} cannot be read: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"the rig config {path} is not JSON: {exc}") from None
    return parse(document, str(path))
