"""One WidowX AI arm through Trossen's own driver (`trossen_arm`, one driver per arm).

Tool frame: the driver reports the end-effector frame of the follower's jaw (x out of the hand, the
carriages sliding along y). The API's tool frame is robosuite's, so that a program means the same by a
rotation on every backend: z out of the hand, the jaw closing along x. TOOL_FROM_DRIVER maps one onto
the other. Every motion is started non-blocking and watched by the caller in short ticks, so that the
episode's limits can halt it at any moment (`halt`: hold the joints where they are now).

The driver's failures come in two kinds: a LogicError is a refused command (no inverse kinematics for a
target, a trajectory check failing), raised at once and told to the program; a RuntimeError is the
controller in an error state (a joint overheated, a limit exceeded, the link lost), which ends the episode
as `arm_fault`. A LogicError raised by a later call is a motion that failed inside the driver's daemon: a
fault as well.
"""

from __future__ import annotations

import numpy as np
import trossen_arm as ta
from scipy.spatial.transform import Rotation

from worker.rig.config import ArmConfig

# Columns: the API tool axes (x: jaw, y, z: out of the hand) in the driver's end-effector frame.
TOOL_FROM_DRIVER = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


class ArmFault(Exception):
    """The arm's controller is in an error state or lost: the episode ends (exit reason `arm_fault`)."""


class WidowXArm:
    def __init__(self, config: ArmConfig):
        self.config = config
        self.driver = ta.TrossenArmDriver()
        self.connected = False

    # --- the driver's calls, their failures translated ------------------------------------------
    def _call(self, what: str, fn, *args, refusable: bool = False):
        try:
            return fn(*args)
        except ta.LogicError as exc:
            if refusable:
                raise ValueError(f"{self.config.name} refused the motion: {_first_line(exc)}") from None
            raise ArmFault(f"{self.config.name}: the driver stopped ({what}): {_first_line(exc)}") from None
        except RuntimeError as exc:  # trossen_arm.RuntimeError: the controller's error state, a lost link
            raise ArmFault(f"{self.config.name}: {what} failed: {_first_line(exc)}") from None

    def connect(self, clear_error: bool = True) -> None:
        """Configure the driver (by default clearing an error state left from before) and hold the arm
        where it is."""
        self._call("connecting", self.driver.configure, ta.Model.wxai_v0, ta.StandardEndEffector.wxai_v0_follower,
                   self.config.ip, clear_error, self.config.connect_timeout_s)
        self.connected = True
        self._call("setting position mode", self.driver.set_all_modes, ta.Mode.position)
        self.halt()

    def _reconnect(self) -> None:
        """After a refused motion: the driver's daemon may still fail on the refused trajectory (and raise
        that on a later call), so the driver is set up afresh. An error state of the controller is not
        cleared here: it raises, as a fault."""
        try:
            self.driver.cleanup()
        except (RuntimeError, ta.LogicError):
            pass
        self.connected = False
        self.connect(clear_error=False)

    # --- state ----------------------------------------------------------------------------------
    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The tool's position and rotation (API tool axes) in this arm's base frame."""
        cartesian = np.asarray(self._call("reading the pose", self.driver.get_cartesian_positions), dtype=float)
        return cartesian[:3], Rotation.from_rotvec(cartesian[3:]).as_matrix() @ TOOL_FROM_DRIVER

    def joints(self) -> np.ndarray:
        return np.asarray(self._call("reading the joints", self.driver.get_arm_positions), dtype=float)

    def jaw_width(self) -> float:
        # The driver's gripper position is one carriage's travel; the jaw opens by both.
        return 2.0 * float(self._call("reading the jaw", self.driver.get_gripper_position))

    def jaw_effort(self) -> float:
        return float(self._call("reading the jaw effort", self.driver.get_gripper_effort))

    def state(self) -> dict:
        pos, rot = self.pose()
        return {"joints": self.joints().tolist(), "eef_pos": pos.tolist(),
                "eef_rotvec": Rotation.from_matrix(rot).as_rotvec().tolist(), "jaw_width": self.jaw_width()}

    def controller_version(self) -> str:
        return str(self._call("reading the firmware version", self.driver.get_controller_version))

    # --- motion ---------------------------------------------------------------------------------
    def start_move(self, pos: np.ndarray, rot: np.ndarray, seconds: float, check_samples: int) -> None:
        """Start a straight-line tool motion to (pos, rot) in this arm's base frame, `seconds` long; the
        driver checks `check_samples` points of it for inverse kinematics first (a failure: ValueError)."""
        rotvec = Rotation.from_matrix(rot @ TOOL_FROM_DRIVER.T).as_rotvec()
        goal = [float(v) for v in (*pos, *rotvec)]
        try:
            self._call("moving", lambda: self.driver.set_cartesian_positions(
                goal, ta.InterpolationSpace.cartesian, seconds, False, num_trajectory_check_samples=check_samples),
                refusable=True)
        except ValueError:
            self._reconnect()
            raise

    def start_joints(self, positions, seconds: float) -> None:
        """Command the arm's joints (rad), reached over `seconds` (0: at once, as a teleoperation follower is)."""
        goal = [float(v) for v in positions]
        self._call("moving the joints", self.driver.set_arm_positions, goal, seconds, False)

    def start_jaw(self, width: float, seconds: float) -> None:
        self._call("moving the jaw", self.driver.set_gripper_position, width / 2.0, seconds, False)

    def halt(self) -> None:
        """Emergency stop: hold every joint (and the jaw) where it is now, at once."""
        positions = list(self._call("reading the joints", self.driver.get_all_positions))
        self._call("halting", self.driver.set_all_positions, positions, 0.0, False)

    def close(self) -> None:
        """Halt (best effort) and let the controller go; the arm keeps holding its last position."""
        if not self.connected:
            return
        try:
            self.halt()
        except ArmFault:
            pass
        finally:
            try:
                self.driver.cleanup()
            except (RuntimeError, ta.LogicError):
                pass
            self.connected = False


def _first_line(exc: Exception) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
