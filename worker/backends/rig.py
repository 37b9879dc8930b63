"""The bimanual Trossen WidowX AI rig: the same API on two real 6-DoF arms with parallel jaws, observed by
RealSense D405s (or, for tests and development, trossen-arm-sim controllers and a simulated camera source).

Arms are addressed as on TwoArmHandover: 'robot0' (or 0) and 'robot1' (or 1), and every pose is in
robot0's base frame; where each base stands comes from the rig's calibration file (worker/rig/config.py,
ENCORE_RIG_CONFIG). The tool frame is robosuite's: z out of the hand, the jaw closing along x.

Motion goes through Trossen's driver, one per arm (worker/rig/arm.py). Before anything reaches a
controller, a target is checked against the calibration file's safety limits (a workspace box; a motion
is timed for at most max_speed_m_s and max_turn_rad_s), and the driver checks the trajectory for inverse
kinematics; a refusal is an ApiError. A controller in an error state ends the episode as `arm_fault`.

A motion runs in ticks of CONTROL_PERIOD seconds of wall time (one "step" of the horizon). Between ticks
the backend asks its `watchdog` (set by the episode runner: the wall clock, the program's process gone)
whether to go on; on any end of a motion other than its own (the watchdog, the horizon, a fault, the
worker's shutdown) every arm is halted where it stands, and `close()` halts them again, whatever ended
the episode. Only one episode at a time uses a rig (an exclusive lock on the rig's name).

There is no success predicate: a person judges the episode (sealed bands: trial by trial, by a judge key).
sam3 and ground go to the model server (ENCORE_PERCEPTION_URL); there is no renderer oracle here.
"""

from __future__ import annotations

import fcntl
import os
import time
from importlib.metadata import version

import numpy as np
from scipy.spatial.transform import Rotation

from worker.backends.base import Backend, EpisodeEnded
from worker.backends.descriptor import Descriptor
from worker.backends.motion import angle_between, target_point
from worker.rig import config as rig_config
from worker.rig.arm import ArmFault, WidowXArm
from worker.rig.cameras import make_source

CONTROL_PERIOD = 0.05  # seconds of wall time per tick (one step of the horizon)
JAW_TOLERANCE_M = 0.001
JAW_STALL_M = 0.0003  # per tick, for JAW_STALL_TICKS ticks: closed on something
JAW_STALL_TICKS = 3
TASKS = ("cube_handover", "cup_inversion")

DESCRIPTOR = Descriptor(
    name="rig",
    implementation="worker.backends.rig:RigBackend",
    env_type=110,  # ours: a recording of the WidowX AI rig
    control_period=CONTROL_PERIOD,
    demo_cameras=("cam_high", "cam_front", "cam_left", "cam_right"),
    scene_camera=None,  # no renderer: the captures and the initial state's frames are the record
    packages=("trossen_arm", "numpy"),
    oracle_perception=False,
    judge="human",
    needs_env=rig_config.ENV_VAR,
    replays_states=False,  # demonstrations recorded on the rig carry their frames and signals (worker/rig/record.py)
    # rows distilled for act() go at half the speed limit: the arm lags its goals by about two ticks (on
    # trossen-arm-sim), which keeps it within an act() step of the next row
    act_step_m=0.5 * rig_config.SafetyLimits().max_speed_m_s * CONTROL_PERIOD,
)


class RigBusy(RuntimeError):
    """Another episode held the rig for longer than the wait (an infrastructure failure: tried again later)."""


class RigLock:
    """One episode at a time per rig, whichever worker runs it: an exclusive lock on the rig's name. A second
    worker's episode waits for it (its lease is renewed meanwhile) rather than failing."""

    POLL_SECONDS = 0.2

    def __init__(self, config: rig_config.RigConfig):
        self.path = os.path.join(config.lock_dir, f"encore-rig-{config.name}.lock")
        self.wait_seconds = config.lock_wait_s
        self.fd: int | None = None

    def acquire(self) -> "RigLock":
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
        deadline = time.monotonic() + self.wait_seconds
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    os.close(fd)
                    raise RigBusy(f"the rig is running another episode ({self.path} stayed locked for "
                                  f"{self.wait_seconds:.0f} s): one at a time") from None
                time.sleep(self.POLL_SECONDS)
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing drops the lock
            self.fd = None


class RigBackend(Backend):
    descriptor = DESCRIPTOR
    control_period = CONTROL_PERIOD

    def __init__(self, env_name: str, seed: int, *, horizon: int, cameras: list[str], scene: dict,
                 config: rig_config.RigConfig | None = None):
        if env_name not in TASKS:
            raise ValueError(f"unknown rig task {env_name!r}; known: {', '.join(TASKS)}")
        if scene:
            raise ValueError(f"the rig takes no scene overrides (the operator arranges the scene), got {sorted(scene)}")
        self.config = config or rig_config.load()
        known = [c.name for c in self.config.cameras]
        missing = [cam for cam in cameras if cam not in known]
        if missing:
            raise ValueError(f"this rig has no camera {missing}; it has {', '.join(known)}")
        super().__init__(horizon=horizon, cameras=cameras)
        self.env_name, self.seed = env_name, seed
        self.arms = tuple(arm.name for arm in self.config.arms)
        self.limits = self.config.safety
        self.units: list[WidowXArm] = []
        self.source = None
        self._next_tick = time.monotonic()
        self.lock = RigLock(self.config).acquire()
        try:
            for arm in self.config.arms:
                unit = WidowXArm(arm)
                self.units.append(unit)
                unit.connect()  # a failure here is the infrastructure's: the episode is retried
            self.source = make_source(self.config)
        except BaseException:
            self.close()
            raise

    # --- frames ----------------------------------------------------------------------------------
    def _base(self, i: int) -> np.ndarray:
        return self.config.arms[i].base

    def _pose(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Arm i's tool pose in robot0's base frame."""
        pos, rot = self._guard(self.units[i].pose)
        base = self._base(i)
        return base[:3, :3] @ pos + base[:3, 3], base[:3, :3] @ rot

    def _to_arm(self, i: int, pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        base = self._base(i)
        return base[:3, :3].T @ (pos - base[:3, 3]), base[:3, :3].T @ rot

    # --- sensing ---------------------------------------------------------------------------------
    def capture(self, cam: str) -> dict:
        self.check_camera(cam)
        return self.source.capture(cam)

    def eef(self, arm=None) -> dict:
        pos, rot = self._pose(self.arm_index(arm))
        x, y, z, w = Rotation.from_matrix(rot).as_quat()
        return {"pos": pos, "quat": np.array([w, x, y, z])}

    def tool_rotation(self, arm=None) -> np.ndarray:
        return self._pose(self.arm_index(arm))[1]

    def gripper(self, arm=None) -> dict:
        unit = self.units[self.arm_index(arm)]
        effort = abs(self._guard(unit.jaw_effort)) / self.limits.max_jaw_effort_n
        return {"width": self._guard(unit.jaw_width), "effort": float(min(effort, 1.0))}

    # --- acting ----------------------------------------------------------------------------------
    def _check_target(self, point: np.ndarray) -> None:
        low, high = np.asarray(self.limits.workspace_min), np.asarray(self.limits.workspace_max)
        if np.any(point < low) or np.any(point > high):
            raise ValueError(f"target {np.round(point, 4).tolist()} is outside the rig's workspace "
                             f"{list(low)}..{list(high)} (robot0's base frame, m)")

    @staticmethod
    def _rotation(R) -> np.ndarray | None:
        if R is None:
            return None
        rot = np.asarray(R, dtype=float)
        if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-3) or np.linalg.det(rot) <= 0:
            raise ValueError("R must be a 3x3 rotation matrix (orthonormal, determinant +1)")
        return rot

    def move(self, xyz, R=None, arm=None) -> float:
        i = self.arm_index(arm)
        goal = target_point(xyz)
        self._check_target(goal)
        return self._move(i, goal, self._rotation(R))

    def move_path(self, pts, R=None, arm=None) -> float:
        i = self.arm_index(arm)
        points = [target_point(p) for p in pts]
        for point in points:  # the whole path is checked before the arm moves at all
            self._check_target(point)
        rot, residual = self._rotation(R), 0.0
        for point in points:
            residual = self._move(i, point, rot)
        return residual

    def _move(self, i: int, goal: np.ndarray, goal_rot: np.ndarray | None) -> float:
        pos, rot = self._pose(i)
        goal_rot = rot if goal_rot is None else goal_rot
        seconds = max(self.limits.min_motion_s, float(np.linalg.norm(goal - pos)) / self.limits.max_speed_m_s,
                      angle_between(goal_rot, rot) / self.limits.max_turn_rad_s)
        arm_pos, arm_rot = self._to_arm(i, goal, goal_rot)
        self._guard(self.units[i].start_move, arm_pos, arm_rot, seconds, self.limits.trajectory_check_samples)
        started = time.monotonic()
        while True:
            self._tick()
            elapsed = time.monotonic() - started
            if elapsed < seconds:
                continue
            residual = float(np.linalg.norm(goal - self._pose(i)[0]))
            if residual < self.limits.position_tolerance_m or elapsed >= seconds + self.limits.settle_seconds:
                return residual

    def grip(self, w: float, arm=None) -> float:
        i = self.arm_index(arm)
        if not np.isfinite(w):
            raise ValueError(f"a jaw width is a finite number of metres, got {w!r}")
        width = float(np.clip(w, 0.0, self.limits.max_jaw_m))
        unit = self.units[i]
        self._guard(unit.start_jaw, width, self.limits.grip_seconds)
        started, previous, still = time.monotonic(), self._guard(unit.jaw_width), 0
        while time.monotonic() - started < self.limits.grip_seconds + self.limits.settle_seconds:
            self._tick()
            now = self._guard(unit.jaw_width)
            if abs(now - width) < JAW_TOLERANCE_M:
                break
            still = still + 1 if abs(now - previous) < JAW_STALL_M else 0
            previous = now
            if still >= JAW_STALL_TICKS and time.monotonic() - started > self.limits.grip_seconds / 2:
                break  # closed on something: it squeezes on, holding
        return self._guard(unit.jaw_width)

    def act(self, action: list[float]) -> None:
        """One tick of both arms: per arm, in order, x, y, z (m) and an axis-angle rotation (rad) in robot0's
        base frame, then the jaw width (m); 14 numbers. Each target is held to the safety limits."""
        per_arm = 7
        if len(action) != per_arm * len(self.units):
            raise ValueError(f"the rig's action has {per_arm * len(self.units)} numbers: per arm x, y, z (m), an "
                             f"axis-angle rotation (rad), both in robot0's base frame, and a jaw width (m)")
        action = np.asarray(action, dtype=float)
        step = self.limits.act_step_m(CONTROL_PERIOD)
        for i, unit in enumerate(self.units):
            block = action[i * per_arm:(i + 1) * per_arm]
            goal = target_point(block[:3])
            self._check_target(goal)
            pos, _ = self._pose(i)
            if np.linalg.norm(goal - pos) > step:
                raise ValueError(f"an act() step moves a tool at most {step:.4f} m; arm {i} was asked "
                                 f"{np.linalg.norm(goal - pos):.4f} m")
            arm_pos, arm_rot = self._to_arm(i, goal, Rotation.from_rotvec(block[3:6]).as_matrix())
            self._guard(unit.start_move, arm_pos, arm_rot, CONTROL_PERIOD, 0)
            self._guard(unit.start_jaw, float(np.clip(block[6], 0.0, self.limits.max_jaw_m)), CONTROL_PERIOD)
        self._tick()

    # --- the episode's limits reach every motion ---------------------------------------------------
    def _tick(self) -> None:
        def once() -> bool:
            self._heed_watchdog()
            self._next_tick = max(self._next_tick + CONTROL_PERIOD, time.monotonic())
            time.sleep(max(self._next_tick - time.monotonic(), 0.0))
            self._heed_watchdog()  # a limit reached in this tick's sleep reached into the motion, even its last tick
            return False  # no success predicate: a person judges the rig's episodes

        try:
            self._advance(once)
        except BaseException:  # the watchdog, the horizon, the worker's shutdown: stop every arm now
            self.halt()
            raise

    def _heed_watchdog(self) -> None:
        reason = self.watchdog() if self.watchdog is not None else None
        if reason is not None:
            raise EpisodeEnded(reason, f"{reason}: the motion under way was stopped and the arms halted")

    def _guard(self, fn, *args):
        """A driver call; a controller fault halts every arm and ends the episode as arm_fault."""
        try:
            return fn(*args)
        except ArmFault as fault:
            self.halt()
            raise EpisodeEnded("arm_fault", str(fault)) from None

    def halt(self) -> None:
        """Emergency stop of every arm (best effort per arm: one arm's fault does not spare the other)."""
        for unit in self.units:
            if unit.connected:
                try:
                    unit.halt()
                except ArmFault:
                    pass

    # --- the harness's record --------------------------------------------------------------------
    def initial_state(self) -> dict:
        """Every camera's frame and both arms' state, before the program starts."""
        arms = {name: self._guard(unit.state) for name, unit in zip(self.arms, self.units)}
        return {"arms": arms, "frames": self.source.capture_all()}

    def robot_observation(self) -> dict[str, np.ndarray]:
        obs = {}
        for i, unit in enumerate(self.units):
            eef = self.eef(i)
            width = self._guard(unit.jaw_width)
            obs[f"robot{i}_eef_pos"], obs[f"robot{i}_eef_quat"] = eef["pos"], eef["quat"]
            obs[f"robot{i}_gripper_qpos"] = np.array([width / 2, -width / 2])
            obs[f"robot{i}_joint_pos"] = self._guard(unit.joints)
        return obs

    def versions(self) -> dict:
        found = {package: version(package) for package in self.descriptor.packages}
        found["rig"] = self.config.name
        found["controllers"] = [unit.controller_version() if unit.connected else None for unit in self.units]
        return found

    def close(self) -> None:
        for unit in self.units:
            unit.close()  # halts first
        self.units = []
        if self.source is not None:
            self.source.close()
            self.source = None
        self.lock.release()
