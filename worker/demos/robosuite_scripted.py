"""Scripted waypoint demonstrators for the robosuite tasks, standing in for teleoperation.

Each demonstrator plans its waypoints from privileged simulator state (object poses read from
env.sim) and drives the arms with the backend's own `move` and `grip`, so a demonstration moves the
way a policy program on the API moves. Every control step is recorded through `backend.observer`:
the observations before the step, the flat state `env.sim.get_state().flatten()` (robosuite's
[time, qpos, qvel]) and the action vector applied.

The gripper component of a recorded action is the jaw command the step holds in robosuite's own
convention, -1 open .. +1 close: `grip()` sets the finger servo targets directly and steps with a
gripper action of 0 ("hold"), which says nothing about the jaw. The demonstrators only open and
close fully, so the recorded command is exactly -1 or +1, which at the ends of the jaw's travel is
also what robosuite's gripper does with it (the target is clipped there): replayed through env.step,
the actions reproduce the jaw up to robosuite's 5-step ramp after each change.

Poses are in robot0's base frame throughout, as the API reports them. Top-down tool rotations point
the tool's z axis down with the jaw closing along a horizontal direction at angle `yaw`.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from worker.backends.base import EpisodeEnded
from worker.backends.cameras import CameraRig
from worker.backends.robosuite import JAW_OPEN_M, VISUAL_GEOM_GROUPS, RobosuiteBackend
from worker.demos.hdf5 import Episode

SETTLE_STEPS = 5  # recorded after success, so that the end state is in the demonstration
OPEN_M = JAW_OPEN_M
GRASP_ATTEMPTS = 3
PEG_HALF_HEIGHT_M = 0.1  # robosuite's pegs_arena.xml
NUT_HALF_HEIGHT_M = 0.01  # round-nut.xml
HANDLE_OUTWARD_M = 0.01  # the nut is grasped this far out along its handle from the handle's site
CAN_CORNER_MARGIN_M = (0.045, 0.05)  # from the dividers' crossing: the can's radius, the divider's half-width, play
CAN_RELEASE_M = 0.11  # the can's centre above the bin's base when the jaw opens
BIN_WALL_HEIGHT_M = 0.1  # bins_arena.xml
CAN_CLEARANCE_M = 0.04  # the carried can's bottom above the bins' walls
NUT_RING_HEADING = (-math.radians(50), math.radians(50))  # the ring beyond the handle, away from the robot
DOOR_GRASP_RADIUS_M = 0.1  # from the latch axis, along the handle bar (0.15 long)
DOOR_JAW_SIGN = -1.0  # the jaw axis straight down: the grasp pose the arm reaches (+1 is out of reach)
# The latch clears the frame once turned past about 1.2 rad either way (its travel ends at 1.57).
# Turning the bar's free end up (negative) takes the last wrist joint away from the end of its travel.
DOOR_TURN_RAD = -1.4
DOOR_PULL_RAD = 0.4  # the hinge's travel; robosuite's success is past 0.3
HANDOVER_HEAD_CLEARANCE_M = 0.025  # robot0 grasps the handle this far from the head
HANDOVER_MEET_X_M = 0.5
HANDOVER_END_Y_M = 0.62  # where the handle's free end is held (robot1's base is at y = 1.2)
HANDOVER_HEIGHT_M = 0.3  # above the table; robosuite's success needs the hammer 0.1 m up
HANDOVER_INSIDE_M = 0.018  # robot1's tool point this far inside the handle's end (its palm is 0.026 behind)
HANDOVER_JAW_SIGN = -1.0  # robot1's jaw axis straight down (up leaves its hand short of the pose)
HANDOVER_END_HEADING = (math.radians(70), math.radians(110))  # the handle's free end points at robot1 (+y)
WRIST_MARGIN_RAD = 0.15  # kept from the ends of the last wrist joint's travel


# --- geometry ------------------------------------------------------------------------------------
def _down(yaw: float) -> np.ndarray:
    """The top-down tool rotation whose jaw closes along (cos yaw, sin yaw, 0)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def _yaw(R: np.ndarray) -> float:
    """The heading of a frame's x axis in the horizontal plane."""
    return math.atan2(R[1, 0], R[0, 0])


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _nearest(candidate: float, reference: float, period: float) -> float:
    """candidate + k * period closest to reference."""
    return reference + ((candidate - reference + period / 2) % period - period / 2)


def _turn_into(heading: float, allowed: tuple[float, float], low: float, high: float) -> float | None:
    """The smallest turn in [low, high] that brings `heading` into the window `allowed` (all radians)."""
    best = None
    for turn in np.radians(np.arange(-180.0, 180.5, 1.0)):
        if low <= turn <= high and allowed[0] <= _wrap(heading + turn) <= allowed[1]:
            if best is None or abs(turn) < abs(best):
                best = float(turn)
    return best


def _rotate_about(axis: np.ndarray, anchor: np.ndarray, angle: float, pos: np.ndarray, R: np.ndarray):
    turn = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
    return anchor + turn @ (pos - anchor), turn @ R


# --- recording -----------------------------------------------------------------------------------
class _Recorder:
    """The backend's observer: one episode row per control step, taken just before the step."""

    def __init__(self, backend: RobosuiteBackend, cameras: list[str], image_size: int, episode: Episode):
        self.backend, self.cameras, self.episode = backend, cameras, episode
        # Views are drawn from a copy of the recorded state with its kinematics brought up to date: after
        # env.step the sim's positions lag its state by one physics substep (robosuite steps last), and
        # updating the sim itself would nudge the physics. So a view is what render_state draws of the state.
        self.view_data = mujoco.MjData(backend.model)
        self.rig = None
        if cameras:
            self.rig = CameraRig(backend.model, self.view_data, base_body=backend.base_body, size=image_size)
            self.rig.renderer.option.geomgroup[:] = VISUAL_GEOM_GROUPS  # visual geoms only, like capture()
            self.rig.renderer.option.sitegroup[:] = 0

    def observe(self) -> dict[str, np.ndarray]:
        b = self.backend
        obs = b.robot_observation()
        if self.cameras:
            data, view = b.data, self.view_data
            view.time, view.qpos[:], view.qvel[:] = data.time, data.qpos, data.qvel
            mujoco.mj_forward(b.model, view)
            for cam in self.cameras:
                obs[f"{cam}_image"] = np.flipud(self.rig.rgb(cam))  # row 0 at the bottom, as robosuite stores images
        return obs

    def __call__(self, action: np.ndarray) -> None:
        self._finish_previous()
        recorded = np.array(action, dtype=np.float64)
        for part in self.backend._parts:
            # the jaw command this step holds: robosuite's finger-1 target level is +1 open, -1 closed
            recorded[part["grip_slice"]] = -float(np.asarray(part["gripper"].current_action, dtype=float).ravel()[0])
        self.episode.add(action=recorded, state=self.backend.env.sim.get_state().flatten(), reward=0.0,
                         obs=self.observe())

    def _finish_previous(self) -> None:
        """The reward of the last recorded step, known once it has been taken: robosuite's sparse reward."""
        if len(self.episode):
            self.episode.rewards[-1] = float(self.backend.env._check_success())

    def finish(self) -> None:
        self._finish_previous()


# --- the demonstrator's motions ------------------------------------------------------------------
class _Script:
    """Privileged views of the scene and the motions the scripts are written in."""

    def __init__(self, backend: RobosuiteBackend):
        self.b = backend

    # scene, in robot0's base frame
    def body(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        body = self.b.data.body(name)
        return self.b._to_base(body.xpos.copy(), body.xmat.reshape(3, 3).copy())

    def geom(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        geom = self.b.data.geom(name)
        return self.b._to_base(geom.xpos.copy(), geom.xmat.reshape(3, 3).copy())

    def site(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        site = self.b.data.site(name)
        return self.b._to_base(site.xpos.copy(), site.xmat.reshape(3, 3).copy())

    def joint_axis(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """A hinge's anchor and axis in the base frame."""
        joint = self.b.data.joint(name)
        anchor, _ = self.b._to_base(joint.xanchor.copy())
        _, Rb = self.b._base()
        return anchor, Rb.T @ joint.xaxis

    def qpos(self, joint: str) -> float:
        return float(self.b.data.joint(joint).qpos[0])

    def tool(self, arm=0) -> tuple[np.ndarray, np.ndarray]:
        return self.b.eef(arm)["pos"], self.b.tool_rotation(arm)

    def _wrist(self, arm=0) -> tuple[float, float, float]:
        """The tool's heading unwrapped along the last wrist joint's travel, and the headings at the
        ends of that travel (less a margin): with the tool pointing down, joint 7 + heading is fixed."""
        index = self.b.arm_index(arm)
        robot = self.b.env.robots[index]
        joint = robot.robot_joints[-1]
        q7 = self.qpos(joint)
        low, high = self.b.model.jnt_range[self.b.model.joint(joint).id]
        heading = _yaw(self.b.tool_rotation(arm))
        # heading = c - q7 (mod 2 pi): unwrap the heading so that its change is joint 7's change
        return heading, heading - (high - WRIST_MARGIN_RAD - q7), heading + (q7 - (low + WRIST_MARGIN_RAD))

    def jaw_yaw(self, directions: list[float], arm=0, period: float = math.pi, *,
                heading: float | None = None, allowed: tuple[float, float] | None = None) -> float:
        """Of the jaw headings that fit the object (each as good turned by `period`), the one the hand
        reaches with the least wrist turn from where it points now, within the wrist's travel.

        With `heading` and `allowed`, the hand will later turn the held object about the vertical so
        that `heading` (of some direction fixed to the object) comes into the window `allowed`: the
        jaw heading is then one from which that turn stays within the wrist's travel too.
        """
        current, low, high = self._wrist(arm)
        best, best_cost = None, math.inf
        for direction in directions:
            base = _nearest(direction, current, period)
            for option in (base + k * period for k in range(-4, 5)):
                if not low <= option <= high:
                    continue
                cost = abs(option - current)
                if heading is not None:
                    turn = _turn_into(heading, allowed, low - option, high - option)
                    if turn is None:
                        continue
                    cost += abs(turn)
                if cost < best_cost:
                    best, best_cost = option, cost
        if best is None:
            raise _Failed("no jaw heading within the wrist's travel")
        return best

    def turn_for(self, heading_now: float, allowed: tuple[float, float], arm=0) -> float:
        """The smallest turn of the tool about the vertical that brings a held object's heading from
        heading_now into the window `allowed` (radians, -pi..pi), keeping the wrist within its travel."""
        current, low, high = self._wrist(arm)
        turn = _turn_into(heading_now, allowed, low - current, high - current)
        if turn is None:
            raise _Failed("the held object cannot be turned that way within the wrist's travel")
        return turn

    # motions
    def move(self, pos, R=None, arm=0) -> float:
        return self.b.move(np.asarray(pos, dtype=float), R, arm)

    def path(self, points, R=None, arm=0) -> float:
        residual = 0.0
        for point in points:
            residual = self.move(point, R, arm)
        return residual

    def open(self, arm=0) -> float:
        return self.b.grip(OPEN_M, arm)

    def close(self, arm=0) -> float:
        return self.b.grip(0.0, arm)

    def hold(self, steps: int) -> None:
        for _ in range(steps):
            self.b._advance(lambda: self.b._step({}))

    def pick(self, locate, *, above: float, min_width: float, arm=0, lift: float | None = None):
        """Open, come down on the grasp pose `locate()` gives ((pos, R), planned afresh each attempt),
        close, and check the jaw closed on something (its width); retry from above if it did not."""
        for _ in range(GRASP_ATTEMPTS):
            self.open(arm)
            pos, R = locate()
            self.move(pos + [0.0, 0.0, above], R, arm)
            pos, R = locate()  # again, from above: the scene may have settled meanwhile
            self.move(pos + [0.0, 0.0, above], R, arm)
            self.move(pos, R, arm)
            width = self.close(arm)
            if width > min_width:
                if lift is not None:
                    self.move(pos + [0.0, 0.0, lift], R, arm)
                return pos, R
            self.move(self.tool(arm)[0] + [0.0, 0.0, above], None, arm)
        raise _Failed("the jaw closed on air on every attempt")


class _Failed(Exception):
    pass


# --- one script per task -------------------------------------------------------------------------
def _box_grasp(s: _Script, body: str, arm=0):
    """A box lying on a face: grasped at its centre, the jaw across a pair of its side faces."""
    def locate():
        pos, R = s.body(body)
        yaw = s.jaw_yaw([_yaw(R), _yaw(R) + math.pi / 2], arm, period=math.pi)
        return pos, _down(yaw)
    return locate


def lift(s: _Script) -> None:
    s.pick(_box_grasp(s, "cube_main"), above=0.08, min_width=0.03)
    s.move(s.body("cube_main")[0] + [0.0, 0.0, 0.15])
    s.hold(40)


def stack(s: _Script) -> None:
    _, R = s.pick(_box_grasp(s, "cubeA_main"), above=0.08, min_width=0.03, lift=0.12)
    held = s.tool()[0] - s.body("cubeA_main")[0]  # tool point relative to the held cube
    half_a = s.b.env.cubeA.size[2]
    cube_b, _ = s.body("cubeB_main")
    top_b = cube_b[2] + s.b.env.cubeB.size[2]
    over = np.array([cube_b[0], cube_b[1], top_b + half_a]) + held
    s.move(over + [0.0, 0.0, 0.08], R)
    s.move(over + [0.0, 0.0, 0.01], R)
    s.open()
    s.move(s.tool()[0] + [0.0, 0.0, 0.08], R)
    s.hold(40)


def pick_place_can(s: _Script) -> None:
    def locate():
        pos, _ = s.body("Can_main")
        yaw = s.jaw_yaw([_yaw(s.b.tool_rotation())], period=math.pi)  # a cylinder: any heading
        return pos + [0.0, 0.0, 0.01], _down(yaw)
    _, R = s.pick(locate, above=0.10, min_width=0.03, lift=0.15)
    # The can's quadrant of bin2 runs from the bin's centre (where its dividers cross) to its +x and +y
    # walls; the can goes into the quadrant's corner nearest the robot, clear of the dividers.
    goal = s.b._to_base(np.array(s.b.env.bin2_pos, dtype=float) + [*CAN_CORNER_MARGIN_M, 0.0])[0]
    start = s.tool()[0]
    held = start - s.body("Can_main")[0]
    # low over the bins' walls (the can's bottom clears them by CAN_CLEARANCE_M): the far bin's corner is
    # near the arm's reach, which shrinks as the hand goes up
    carry = goal[2] + BIN_WALL_HEIGHT_M + CAN_CLEARANCE_M + s.b.env.objects[-1].bottom_offset[2] * -1 + held[2]
    over = np.array([goal[0] + held[0], goal[1] + held[1], carry])
    s.move([start[0], start[1], carry], R)
    start = s.tool()[0]
    s.path([start + (over - start) * f for f in (0.5, 1.0)], R)
    s.move([goal[0] + held[0], goal[1] + held[1], goal[2] + CAN_RELEASE_M + held[2]], R)
    s.open()
    s.move(s.tool()[0] + [0.0, 0.0, 0.10], R)
    s.hold(40)


def nut_assembly_round(s: _Script) -> None:
    def locate():
        pos, R = s.site("RoundNut_handle_site")
        pos = pos + R[:, 0] * HANDLE_OUTWARD_M  # the pads clear of the ring's outer edge
        ring = -R[:, 0]  # from the handle towards the ring
        return pos, _down(s.jaw_yaw([_yaw(R) + math.pi / 2],  # the jaw across the handle
                                    heading=math.atan2(ring[1], ring[0]), allowed=NUT_RING_HEADING))
    _, R = s.pick(locate, above=0.08, min_width=0.015, lift=0.12)
    peg, _ = s.body("peg2")
    peg_top = peg[2] + PEG_HALF_HEIGHT_M
    table = s.b._to_base(np.array(s.b.env.table_offset, dtype=float))[0][2]
    # Turn the nut about the tool so that its ring lies beyond the handle, away from the robot: the
    # hand then stays well within reach while the ring is over the peg.
    tool, nut = s.tool()[0], s.body("RoundNut_main")[0]
    offset = nut - tool
    turn = s.turn_for(math.atan2(offset[1], offset[0]), NUT_RING_HEADING)
    spin = Rotation.from_euler("z", turn).as_matrix()
    R = spin @ R
    offset = spin @ offset
    over = np.array([peg[0], peg[1], peg_top + 0.03]) - offset
    s.move(over + [0.0, 0.0, 0.03], R)
    s.move(over, R)
    for _ in range(3):  # re-centre the ring over the peg from where the nut really hangs
        nut = s.body("RoundNut_main")[0]
        error = np.array([peg[0] - nut[0], peg[1] - nut[1], 0.0])
        if np.linalg.norm(error) < 0.003:
            break
        s.move(s.tool()[0] + error, R)
    nut = s.body("RoundNut_main")[0]
    s.move(s.tool()[0] + [0.0, 0.0, table + NUT_HALF_HEIGHT_M + 0.01 - nut[2]], R)
    s.open()
    s.move(s.tool()[0] + [0.0, 0.0, 0.12], R)
    s.hold(40)


def door(s: _Script) -> None:
    """Grasp the handle bar from the front (the jaw closing across its height), turn it about the latch
    axis until the latch clears the frame, then pull the door round its hinge, all as rigid motions of
    the grasped handle about the two joints' axes."""
    anchor, axis = s.joint_axis("Door_latch_joint")  # the latch axis points from the handle into the door
    end, _ = s.site("Door_handle")  # the free end of the handle bar
    radial = end - anchor
    radial -= axis * (radial @ axis)
    grasp = end - radial / np.linalg.norm(radial) * (np.linalg.norm(radial) - DOOR_GRASP_RADIUS_M)
    jaw = np.array([0.0, 0.0, DOOR_JAW_SIGN])
    R = np.column_stack([jaw, np.cross(axis, jaw), axis])
    for _ in range(GRASP_ATTEMPTS):
        s.open()
        s.move(grasp - axis * 0.10, R)
        s.move(grasp - axis * 0.01, R)
        if s.close() > 0.03:
            break
        s.move(s.tool()[0] - axis * 0.10, R)
    else:
        raise _Failed("the jaw closed on air on every attempt")
    grasp = s.tool()[0]
    for angle in np.linspace(0.0, DOOR_TURN_RAD, 6)[1:]:  # the bar's free end goes up
        s.move(*_rotate_about(axis, anchor, angle, grasp, R))
    turned, R_turned = _rotate_about(axis, anchor, DOOR_TURN_RAD, grasp, R)
    hinge_anchor, hinge_axis = s.joint_axis("Door_hinge")
    for angle in np.linspace(0.0, DOOR_PULL_RAD, 5)[1:]:  # the door swings towards the robot
        s.move(*_rotate_about(hinge_axis, hinge_anchor, angle, turned, R_turned))
    s.hold(40)


def two_arm_handover(s: _Script) -> None:
    """robot0 picks the hammer by its handle next to the head and holds it up with the handle's free
    end pointing at robot1; robot1 takes that end from straight ahead (its hand beyond the end, clear
    of robot0's); robot0 lets go and backs off."""
    hammer = s.b.env.hammer
    half = hammer.handle_length / 2

    def handle_axis():
        pos, R = s.geom("hammer_handle")
        return pos, R[:, 2]  # the handle runs along its local z, the head at +z

    def locate():
        pos, axis = handle_axis()
        point = pos + axis * (half - HANDOVER_HEAD_CLEARANCE_M)
        butt = -axis  # from the grasp towards the handle's free end
        return point, _down(s.jaw_yaw([math.atan2(axis[1], axis[0]) + math.pi / 2],
                                      heading=math.atan2(butt[1], butt[0]), allowed=HANDOVER_END_HEADING))
    _, R0 = s.pick(locate, above=0.08, min_width=0.02, lift=0.10)

    # Turn the hammer so that the handle's free end points at robot1 (+y), and lift it to the meeting point.
    tool = s.tool(0)[0]
    pos, axis = handle_axis()
    butt = pos - axis * half - tool
    turn = s.turn_for(math.atan2(butt[1], butt[0]), HANDOVER_END_HEADING, arm=0)
    spin = Rotation.from_euler("z", turn).as_matrix()
    R0 = spin @ R0
    reach = float(np.linalg.norm((spin @ butt)[:2]))
    table = s.b._to_base(np.array(s.b.env.table_offset, dtype=float))[0][2]
    meet = np.array([HANDOVER_MEET_X_M, HANDOVER_END_Y_M - reach, table + HANDOVER_HEIGHT_M])
    s.move(tool + [0.0, 0.0, 0.1], R0, arm=0)
    s.move(meet, R0, arm=0)
    s.hold(5)

    # robot1 comes at the handle's end along the handle, its jaw closing across it vertically.
    pos, axis = handle_axis()
    end = pos - axis * half
    toward = -axis  # from the end outwards, towards robot1
    jaw = np.array([0.0, 0.0, HANDOVER_JAW_SIGN])
    z1 = -toward
    R1 = np.column_stack([jaw, np.cross(z1, jaw), z1])
    s.open(1)
    s.move(end + toward * 0.12, R1, arm=1)
    s.move(end + toward * 0.05, R1, arm=1)
    pos, axis = handle_axis()
    end = pos - axis * half
    s.move(end - (-axis) * HANDOVER_INSIDE_M, R1, arm=1)
    if s.close(1) < 0.02:
        raise _Failed("robot1 closed on air")
    s.hold(5)
    s.open(0)
    s.move(s.tool(0)[0] + [0.0, -0.03, 0.10], R0, arm=0)
    s.hold(40)


SCRIPTS = {
    "Lift": lift,
    "Stack": stack,
    "PickPlaceCan": pick_place_can,
    "NutAssemblyRound": nut_assembly_round,
    "Door": door,
    "TwoArmHandover": two_arm_handover,
}


def demonstrate(env_name: str, seed: int, *, cameras: list[str], image_size: int = 128, max_steps: int = 400,
                scene: dict | None = None) -> Episode:
    if env_name not in SCRIPTS:
        raise ValueError(f"no scripted demonstrator for robosuite task {env_name!r}; known: {', '.join(SCRIPTS)}")
    backend = RobosuiteBackend(env_name, seed, horizon=max_steps, cameras=cameras, scene=scene or {})
    backend.stop_on_success = True
    episode = Episode(model_file=backend.env.sim.model.get_xml(), seed=seed)
    recorder = _Recorder(backend, cameras, image_size, episode)
    backend.observer = recorder
    script = _Script(backend)
    try:
        try:
            SCRIPTS[env_name](script)
        except EpisodeEnded as ended:
            if ended.reason != "success":
                raise
        if backend.succeeded:
            episode.success = True
            # hold still where the hands are now (a move cut short by success left its old targets held)
            backend._hold = [backend._world_pose(i) for i in range(len(backend._parts))]
            for _ in range(SETTLE_STEPS):
                try:
                    backend._advance(lambda: backend._step({}))
                except EpisodeEnded as ended:
                    if ended.reason != "success":
                        break
    except (EpisodeEnded, _Failed):  # the horizon, or a script that gave up: an unsuccessful demonstration
        pass
    finally:
        recorder.finish()
        backend.observer = None
        if recorder.rig is not None:
            recorder.rig.close()
        backend.close()
    return episode
