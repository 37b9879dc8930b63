"""Meta-World 3 (Sawyer, mocap-driven xyz with a fixed wrist), judged by its own `success` signal."""

from __future__ import annotations

import mujoco
import numpy as np
from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE

from worker.backends.base import Backend
from worker.backends.cameras import CameraRig
from worker.backends.motion import PROGRESS_RULE, Progress
from worker.backends.descriptor import Descriptor

DESCRIPTOR = Descriptor(
    name="metaworld",
    implementation="worker.backends.metaworld:MetaWorldBackend",
    demonstrator="worker.demos.metaworld_expert:demonstrate",
    env_type=100,  # ours: robomimic has no number for Meta-World
    control_period=0.0125,  # 5 substeps of 2.5 ms
    demo_cameras=("corner", "topview", "gripperPOV"),
    scene_camera="corner",
    upright_turns=2,  # the corner cameras are mounted upside down
    action_components=tuple(f"d{axis}: the hand's mocap target moved along the robot base frame's {axis} axis, "
                            "1.0 = 1 cm, relative to where it is" for axis in "xyz")
    + ("grip: the jaw's actuator effort, -1 opens .. +1 closes",),
    gripper_component=3,
    jaw_open_m=0.0943,  # its finger joints measure closure: pad-to-pad distance open, measured on 3.1.1
    packages=("mujoco", "metaworld", "gymnasium", "numpy"),
    limits={
        "move": PROGRESS_RULE,
        "act": "act([dx, dy, dz, grip]) is relative: it moves the hand's mocap target by dx, dy, dz along the base "
               "frame's axes (each -1..1; 1.0 = 1 cm) for one 12.5 ms step, and drives the jaw with effort grip "
               "(-1 opens .. +1 closes). move(xyz) takes an absolute position of the tool point (m, base frame).",
        "workspace": "the hand's target is kept within x -0.50..0.50, y 0.40..1.00, z 0.05..0.50 m (Meta-World's "
                     "mocap box; the base frame is the world frame): a target outside it is reached only up to the "
                     "box's edge",
        "jaw_m": [0.024, 0.094],  # fully closed on nothing, and open (tests/test_metaworld_backend.py)
        "joints_rad": {"right_j0": [-3.05, 3.05], "right_j1": [-3.8, -0.5], "right_j2": [-3.04, 3.04],
                       "right_j3": [-3.04, 3.04], "right_j4": [-2.98, 2.98], "right_j5": [-2.98, 2.98],
                       "right_j6": [-4.71, 4.71]},
    },
)
CAMERAS = ["corner", "corner2", "corner3", "corner4", "topview", "behindGripper", "gripperPOV"]

MOVE_TOLERANCE_M = 0.003
MOVE_MAX_STEPS = 150
GRIP_MAX_STEPS = 30
GRIP_TOLERANCE_M = 0.002
# The weld that drags the hand after the mocap body sags a few mm under gravity; an integral term
# learns that offset near the target (and keeps it across moves, since it barely changes).
SAG_GAIN = 0.1
SAG_WINDOW_M = 0.01
ROTATION_TOLERANCE = 1e-2
POS_MARGIN_M = 0.08  # how far past the stock range the Pos axis puts the object

# The jaw: two slide joints driven by position actuators (kp 400) whose targets are +a and -a.
JAW_OPEN_M = DESCRIPTOR.jaw_open_m
JAW_RIGHT_TRAVEL_M = 0.04
JAW_LEFT_TRAVEL_M = 0.03
ACTUATOR_KP = 400.0
ARM_JOINTS = [f"right_j{i}" for i in range(7)]


class MetaWorldBackend(Backend):
    descriptor = DESCRIPTOR
    control_period = DESCRIPTOR.control_period
    resettable = True

    def __init__(self, env_name: str, seed: int, *, horizon: int, cameras: list[str], scene: dict):
        unknown = set(scene) - {"layout"}
        if unknown or scene.get("layout", "stock") not in ("stock", "pos"):
            raise ValueError(f"Meta-World scene overrides are {{'layout': 'stock' | 'pos'}}, not {scene}")
        key = f"{env_name}-goal-observable"
        if key not in ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE:
            raise ValueError(f"unknown Meta-World task {env_name!r}")
        self.env = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[key](seed=seed)  # one frozen layout per seed
        self._relocated = scene.get("layout") == "pos"
        if self._relocated:
            _relocate_object(self.env)
        self.env.reset()
        super().__init__(horizon=min(horizon, self.env.max_path_length), cameras=cameras)
        self.model, self.data = self.env.model, self.env.data
        self._grip_command = -1.0
        self._rig: CameraRig | None = None
        self._rigs: dict[int, CameraRig] = {}  # for render_state, by image size
        self._sag = np.zeros(3)

    def reset(self, seed: int, horizon: int) -> None:
        """The constructor draws the seed's layout in its first reset from NumPy's global generator seeded
        with the seed (its own __init__ draws nothing from it), then freezes it: the same draw, the same resets."""
        outer = np.random.get_state()
        np.random.seed(seed)
        try:
            self.env._freeze_rand_vec = False
            self.env.reset()
        finally:
            self.env._freeze_rand_vec = True
            np.random.set_state(outer)
        self.env.seed(seed)
        if self._relocated:
            _relocate_object(self.env)
        self.env.reset()
        self._new_episode(min(horizon, self.env.max_path_length))
        self._grip_command = -1.0
        self._sag = np.zeros(3)

    # --- sensing -------------------------------------------------------------------------------
    def capture(self, cam: str) -> dict:
        self.check_camera(cam)
        if self._rig is None:
            self._rig = CameraRig(self.model, self.data, base_body="base")
        return self._rig.capture(cam)

    def eef(self, arm=None) -> dict:
        self.arm_index(arm)
        return {"pos": self.env.tcp_center.copy(), "quat": self.data.body("hand").xquat.copy()}

    def tool_rotation(self, arm=None) -> np.ndarray:
        self.arm_index(arm)
        return self.data.body("hand").xmat.reshape(3, 3).copy()

    def _jaw_width(self) -> float:
        return float(np.linalg.norm(self.data.body("rightpad").xpos - self.data.body("leftpad").xpos))

    def gripper(self, arm=None) -> dict:
        self.arm_index(arm)
        squeeze = float(self.data.actuator_force[0]) / ACTUATOR_KP
        return {"width": self._jaw_width(), "effort": float(np.clip(squeeze, 0.0, 1.0))}

    # --- acting --------------------------------------------------------------------------------
    def move(self, xyz, R=None, arm=None) -> float:
        self.arm_index(arm)
        if R is not None and not np.allclose(np.asarray(R), self.tool_rotation(), atol=ROTATION_TOLERANCE):
            raise ValueError("Meta-World's Sawyer wrist is fixed: pass R=None (or the current tool_rotation())")
        target = np.asarray(xyz, dtype=float)
        progress = Progress()
        for _ in range(MOVE_MAX_STEPS):
            error = float(np.linalg.norm(target - self.env.tcp_center))
            if error < MOVE_TOLERANCE_M or progress.stalled(error):
                break
            if error < SAG_WINDOW_M:
                self._sag = np.clip(self._sag + SAG_GAIN * (target - self.env.tcp_center), -SAG_WINDOW_M, SAG_WINDOW_M)
            # The hand follows the mocap body; the tool point sits at the hand's current offset.
            mocap_goal = target + self.data.body("hand").xpos - self.env.tcp_center + self._sag
            delta = np.clip((mocap_goal - self.data.mocap_pos[0]) / self.env.action_scale, -1.0, 1.0)
            self._advance(lambda: self._step(delta))
        return float(np.linalg.norm(target - self.env.tcp_center))

    def grip(self, w: float, arm=None) -> float:
        self.arm_index(arm)
        # The position servo is too weak to travel quickly to a partial opening, so the jaw is driven
        # at full force towards `w` and then held there by the servo (or squeezes, at either end).
        hold = _jaw_command(w)
        previous, settled = self._jaw_width(), 0
        for _ in range(GRIP_MAX_STEPS):
            width = self._jaw_width()
            if abs(hold) < 1.0 and abs(width - w) < GRIP_TOLERANCE_M:
                break
            self._grip_command = hold if abs(hold) == 1.0 else (1.0 if width > w else -1.0)
            self._advance(lambda: self._step(np.zeros(3)))
            settled = settled + 1 if abs(self._jaw_width() - previous) < 1e-4 else 0
            previous = self._jaw_width()
            if settled >= 3:  # closed on something, or at the end of travel
                break
        self._grip_command = hold
        return self._jaw_width()

    def act(self, action: list[float]) -> None:
        """One step of Meta-World's own action: mocap dx, dy, dz (1.0 = 1 cm) and gripper effort."""
        if len(action) != 4:
            raise ValueError("Meta-World's action is [dx, dy, dz, grip] (4 numbers, each in -1..1)")
        action = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        self._grip_command = float(action[3])
        self._advance(lambda: self._step(action[:3]))

    def _step(self, delta: np.ndarray) -> bool:
        action = np.append(delta, self._grip_command).astype(np.float32)
        self._before_step(action)
        _obs, _reward, _terminated, _truncated, info = self.env.step(action)
        return bool(info["success"])

    def load_state(self, state: np.ndarray, model_file: str | None = None) -> None:
        """Put the sim in a recorded flat state (time, qpos, qvel) with its kinematics up to date."""
        nq, nv = self.model.nq, self.model.nv
        if len(state) != 1 + nq + nv:
            raise ValueError(f"a {self.env.__class__.__name__} state has {1 + nq + nv} numbers, not {len(state)}")
        self.data.qpos[:], self.data.qvel[:] = state[1:1 + nq], state[1 + nq:]
        mujoco.mj_forward(self.model, self.data)

    def render_state(self, state: np.ndarray, cameras: list[str], size: int, model_file: str | None = None) -> dict:
        self.load_state(state)
        rig = self._rigs.get(size) or self._rigs.setdefault(size, CameraRig(self.model, self.data, base_body="base",
                                                                            size=size))
        return {cam: rig.rgb(cam) for cam in cameras}

    def robot_observation(self) -> dict[str, np.ndarray]:
        eef = self.eef()
        return {
            "robot0_eef_pos": eef["pos"],
            "robot0_eef_quat": eef["quat"],
            "robot0_gripper_qpos": np.array([self.data.joint("r_close").qpos[0], self.data.joint("l_close").qpos[0]]),
            "robot0_joint_pos": np.array([self.data.joint(j).qpos[0] for j in ARM_JOINTS]),
        }

    def close(self) -> None:
        if self._rig is not None:
            self._rig.close()
        self.env.close()


def _relocate_object(env) -> None:
    """The Pos axis: move the task's object (the first three numbers of the layout) along x to just
    outside the range its stock layouts, and so its demonstrations, come from."""
    low, high = env._random_reset_space.low, env._random_reset_space.high
    layout = env._last_rand_vec.copy()
    centre, width = (low[0] + high[0]) / 2, high[0] - low[0]
    layout[0] += (1.0 if layout[0] <= centre else -1.0) * (width + POS_MARGIN_M)
    env._last_rand_vec = layout


def _jaw_command(width: float) -> float:
    """Actuator target that opens the jaw to `width`; beyond either end, full force that way."""
    closing = JAW_OPEN_M - width  # how far the two pads must travel together
    if closing <= 0:
        return -1.0
    if closing <= 2 * JAW_LEFT_TRAVEL_M:
        return closing / 2
    if closing < JAW_LEFT_TRAVEL_M + JAW_RIGHT_TRAVEL_M:
        return closing - JAW_LEFT_TRAVEL_M
    return 1.0
