"""Where a teleoperated demonstration's commands come from: per follower arm, six joint positions (rad)
and a jaw width (m), asked for at each step of the recording (worker/rig/record.py).

`DriverLeaders` are the operator's leader arms, through Trossen's driver as its own teleoperation
examples use them: each leader is configured with the leader end effector, its joints (and its handle's
jaw) in external-effort mode with zero external effort, so the controller only compensates gravity and
the operator moves the arm freely; its joint positions are read and sent to the follower. `ScriptedLeader`
replays a joint-space trajectory (linear between waypoints) instead: for tests and the simulated rig.
"""

from __future__ import annotations

import abc

import numpy as np

JOINTS = 6
Command = list[tuple[np.ndarray, float]]  # per arm: joint positions (rad), jaw width (m)


class Leader(abc.ABC):
    def start(self) -> None:
        """Ready to be read (called once, before the first command)."""

    @abc.abstractmethod
    def command(self, elapsed_s: float) -> Command | None:
        """Each follower's command `elapsed_s` into the recording; None once the demonstration is over."""

    def close(self) -> None:
        pass


class ScriptedLeader(Leader):
    """A joint-space trajectory: `waypoints` per arm (6 joints and the jaw width), one every `segment_s`
    seconds, linear in between; over after the last one is held for `hold_s`."""

    def __init__(self, waypoints, segment_s: float = 0.5, hold_s: float = 0.25):
        self.waypoints = np.asarray(waypoints, dtype=float)  # (N, arms, 7)
        if self.waypoints.ndim != 3 or self.waypoints.shape[2] != JOINTS + 1 or len(self.waypoints) < 2:
            raise ValueError("a scripted leader needs two or more waypoints of 6 joints and a jaw width per arm")
        self.segment_s, self.hold_s = segment_s, hold_s

    @property
    def duration_s(self) -> float:
        return (len(self.waypoints) - 1) * self.segment_s + self.hold_s

    def command(self, elapsed_s: float) -> Command | None:
        if elapsed_s > self.duration_s:
            return None
        position = min(elapsed_s / self.segment_s, len(self.waypoints) - 1)
        i = min(int(position), len(self.waypoints) - 2)
        blend = position - i
        row = (1 - blend) * self.waypoints[i] + blend * self.waypoints[i + 1]
        return [(arm[:JOINTS].copy(), float(arm[JOINTS])) for arm in row]


class DriverLeaders(Leader):
    """The operator's leader arms (one controller per follower, in the followers' order), for `duration_s`
    seconds. Needs the hardware: the leaders' controllers at `ips`."""

    def __init__(self, ips: list[str], duration_s: float, connect_timeout_s: float = 5.0):
        import trossen_arm as ta

        self.ta, self.ips, self.duration_s, self.timeout = ta, list(ips), duration_s, connect_timeout_s
        self.drivers = []

    def start(self) -> None:
        ta = self.ta
        for ip in self.ips:
            driver = ta.TrossenArmDriver()
            driver.configure(ta.Model.wxai_v0, ta.StandardEndEffector.wxai_v0_leader, ip, False, self.timeout)
            self.drivers.append(driver)
            driver.set_all_modes(ta.Mode.external_effort)  # zero external effort: gravity compensation only
            driver.set_all_external_efforts([0.0] * driver.get_num_joints(), 0.0, False)

    def command(self, elapsed_s: float) -> Command | None:
        if elapsed_s > self.duration_s:
            return None
        # The leader's gripper position is one carriage's travel, as the follower's is; the jaw opens by both.
        return [(np.asarray(d.get_arm_positions(), dtype=float), 2.0 * float(d.get_gripper_position()))
                for d in self.drivers]

    def close(self) -> None:
        """Each leader held where it is (position mode), then let go of."""
        for driver in self.drivers:
            try:
                driver.set_all_modes(self.ta.Mode.position)
                driver.set_all_positions(list(driver.get_all_positions()), 0.0, False)
            except (RuntimeError, self.ta.LogicError):
                pass
            finally:
                try:
                    driver.cleanup()
                except (RuntimeError, self.ta.LogicError):
                    pass
        self.drivers = []


# A cube handover on the simulated rig (worker/rig/simulator.py: the cube at (0.30, -0.10), robot1's base
# 0.6 m to robot0's right), per waypoint [robot0, robot1], each 6 joints (rad) and the jaw width (m). Read
# back from the followers' joints after the rig backend's own move()s to the reference program's poses
# (examples/rig/cube_handover.py: the tool pitched 60 degrees down): ready, over the cube, at it, jaw
# closed, lifted, at the hand-over point (robot1's jaw open), robot1 in, robot1 closed, robot0 open, apart.
_R0_READY = [0.0, 1.0184, 1.0621, -1.091, 0.0, 0.0]
_R1_READY = [0.0, 1.0162, 1.0587, -1.0849, 0.0, 0.0]
_R0_HANDOVER = [-0.9658, 1.8837, 1.9242, -1.2941, -0.4235, -0.8968]
_R1_IN = [0.8579, 1.6756, 1.662, -1.1964, 0.3802, 0.7716]
HANDOVER = [
    [_R0_READY + [0.06], _R1_READY + [0.0]],
    [[-0.4489, 1.2931, 0.9839, -0.785, -0.2107, -0.3832, 0.06], _R1_READY + [0.0]],
    [[-0.4491, 1.3956, 0.6877, -0.3895, -0.2185, -0.395, 0.06], _R1_READY + [0.0]],
    [[-0.4491, 1.3956, 0.6877, -0.3895, -0.2185, -0.395, 0.0], _R1_READY + [0.0]],
    [[-0.4491, 1.2948, 1.1887, -0.9763, -0.2188, -0.3954, 0.0], _R1_READY + [0.0]],
    [_R0_HANDOVER + [0.0], _R1_READY + [0.06]],
    [_R0_HANDOVER + [0.0], _R1_IN + [0.06]],
    [_R0_HANDOVER + [0.0], _R1_IN + [0.0]],
    [_R0_HANDOVER + [0.06], _R1_IN + [0.0]],
    [[0.0, 1.1238, 1.4126, -1.3362, 0.0, 0.0, 0.06], [0.8579, 1.8242, 2.1972, -1.5689, 0.388, 0.7863, 0.0]],
]
# A cup inversion on the simulated rig (the cup at (0.35, -0.60), in front of robot1), read back likewise from
# examples/rig/cup_inversion.py's poses (the tool pitched 45 degrees down): robot0 holds its ready pose while
# robot1 comes up to the cup, grasps its body, lifts it, rolls the wrist half a turn (joint 6, in joint space
# at once), sets it down upside down, lets go and backs away.
_R1_LIFTED = [0.0, 1.0938, 0.8777, -0.5647, 0.0, 0.0]
CUP_INVERSION = [[_R0_READY + [0.0], arm] for arm in (
    _R1_READY + [0.08],
    [0.0, 0.8238, 0.4484, -0.4052, 0.0, 0.0, 0.08],
    [0.0, 1.2432, 0.4606, -0.0094, 0.0, 0.0, 0.08],
    [0.0, 1.2432, 0.4606, -0.0094, 0.0, 0.0, 0.0],
    _R1_LIFTED + [0.0],
    [0.0005, 1.0945, 0.8762, -0.566, 0.0029, 1.4639, 0.0],
    [0.0006, 1.0946, 0.8764, -0.5666, 0.0043, 2.948, 0.0],
    [0.0002, 1.2144, 0.4919, -0.0635, 0.0005, 2.9796, 0.0],
    [0.0002, 1.2144, 0.4919, -0.0635, 0.0005, 2.9796, 0.08],
    [0.0, 0.7063, 0.5028, -0.5759, 0.0, 2.9799, 0.08],
)]
SCRIPTS = {"cube_handover": HANDOVER, "cup_inversion": CUP_INVERSION}


def scripted(env_name: str, segment_s: float = 0.5) -> ScriptedLeader:
    if env_name not in SCRIPTS:
        raise ValueError(f"no scripted leader for {env_name!r}; there is one for {', '.join(SCRIPTS)}")
    return ScriptedLeader(SCRIPTS[env_name], segment_s=segment_s)
