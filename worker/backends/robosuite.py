"""robosuite 1.5 (Franka Panda arms under absolute operational-space control), judged by `_check_success()`.

Frames: every position and rotation this backend returns or accepts (eef pose, move targets, act's
poses, T_base_cam) is in the frame of robot0's base body (`robot0_base`). That holds for both arms of
TwoArmHandover as well: robot1's hand is reported and commanded in robot0's base frame too. The two
robots of TwoArmHandover stand side by side (robosuite's "parallel" configuration), so their bases
differ only by a translation of 1.2 m along y, and a top-down tool rotation means the same for both.

The tool frame is the gripper's `grip_site` (between the finger pads), which is what robosuite's
OSC_POSE controller tracks: its z axis points out of the hand, the jaw closes along its x axis.
Each arm's controller takes absolute world-frame targets; the conversion from robot0's base frame
happens here. Motions are ramped (at most MAX_SPEED_M per step, MAX_TURN_RAD per step) because the
controller tracks a far target badly: the wrist torques saturate and the hand swings off its path.

Cameras are rendered by our own CameraRig (visual geoms only, fast settings), never by robosuite.
`render_state` draws a recorded flat state ([time, qpos, qvel]) of a demonstration the same way, after
loading the demonstration's own MJCF (robomimic's per-demo `model_file`) where it differs from the env's.

Scene overrides: {"layout": "pos"} moves the task objects (or fixtures) outside robosuite's default
initial distribution, see LAYOUT_SHIFTS_M: the placement sampler's x/y ranges are shifted for Lift,
Stack, NutAssemblyRound (both nut samplers), Door (the door body) and TwoArmHandover (the hammer);
for PickPlaceCan the can's source bin `bin1` itself is moved (the can is sampled inside it, so its
range moves with it). Shifts are world x/y, which for the single-arm tasks is robot0's base x/y.
"""

from __future__ import annotations

import inspect
import logging
import math

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from worker.backends.base import Backend
from worker.backends.base_frame import BaseFrame
from worker.backends.cameras import CameraRig
from worker.backends.descriptor import Descriptor
from worker.backends.motion import PROGRESS_RULE, Progress, angle_between, clip_norm, step_toward, target_point, turn_toward


class _QuietRobosuite(logging.Filter):
    """robosuite logs a screenful of warnings at import and per env (macros file, unused controller parts)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR


logging.getLogger("robosuite_logs").addFilter(_QuietRobosuite())

import robosuite  # noqa: E402  (after the log filter)
from robosuite.controllers import load_composite_controller_config  # noqa: E402
from robosuite.environments.manipulation.pick_place import PickPlace  # noqa: E402
from robosuite.models.grippers.panda_gripper import PandaGripper  # noqa: E402

# Task -> robots. TwoArmHandover uses two Pandas side by side ("parallel").
TASKS: dict[str, dict] = {
    "Lift": {"robots": "Panda"},
    "Stack": {"robots": "Panda"},
    "PickPlaceCan": {"robots": "Panda"},
    "NutAssemblyRound": {"robots": "Panda"},
    "Door": {"robots": "Panda"},
    "TwoArmHandover": {"robots": ["Panda", "Panda"], "env_configuration": "parallel"},
}

# The MuJoCo cameras each task's model defines (measured on robosuite 1.5.2).
CAMERAS: dict[str, list[str]] = {
    "Lift": ["frontview", "birdview", "agentview", "sideview", "robot0_robotview", "robot0_eye_in_hand"],
    "Stack": ["frontview", "birdview", "agentview", "sideview", "robot0_robotview", "robot0_eye_in_hand"],
    "PickPlaceCan": ["frontview", "birdview", "agentview", "robot0_robotview", "robot0_eye_in_hand"],
    "NutAssemblyRound": ["frontview", "birdview", "agentview", "sideview", "robot0_robotview", "robot0_eye_in_hand"],
    "Door": ["frontview", "birdview", "agentview", "sideview", "robot0_robotview", "robot0_eye_in_hand"],
    "TwoArmHandover": [
        "frontview", "birdview", "agentview", "sideview",
        "robot0_robotview", "robot0_eye_in_hand", "robot1_robotview", "robot1_eye_in_hand",
    ],
}

# {"layout": "pos"}: world (dx, dy) in metres added to the default placement ranges; for PickPlaceCan
# the offset of bin1. Default ranges (robosuite 1.5.2, relative to each sampler's reference point):
# Lift cube x,y in +-0.03; Stack cubes x,y in +-0.08; NutAssembly nuts x in [-0.115, -0.11] and
# y in [0.11, 0.225] (square) / [-0.225, -0.11] (round); Door x in [0.07, 0.09], y in +-0.01;
# TwoArmHandover hammer x in +-0.1, y in +-0.05; PickPlaceCan bin1 fixed at (0.1, -0.25).
LAYOUT_SHIFTS_M: dict[str, tuple[float, float]] = {
    "Lift": (0.10, 0.12),
    "Stack": (-0.10, 0.18),
    "PickPlaceCan": (-0.10, -0.05),
    "NutAssemblyRound": (0.10, 0.0),
    "Door": (-0.05, 0.10),
    "TwoArmHandover": (0.20, 0.0),  # along the table: across it (y) the hammer falls off
}
LAYOUTS = ("pos",)
# Tasks whose model itself is drawn from the seed (robosuite 1.5.2: Lift's cube size, the handover's hammer):
# another seed needs another model, so these are rebuilt for every episode rather than reset.
MODEL_FROM_SEED = frozenset({"Lift", "TwoArmHandover"})

CONTROL_FREQ = 20
MOVE_TOLERANCE_M = 0.003
ROTATION_TOLERANCE_RAD = math.radians(1.0)
MOVE_MAX_STEPS = 60
# The commanded pose is ramped towards the target: at most MAX_SPEED_M a step, slowing down to
# RAMP_GAIN of the remaining distance near the end (no overshoot), and MAX_TURN_RAD a step.
MAX_SPEED_M = 0.05  # per control step (1 m/s)
MIN_SPEED_M = 0.002
RAMP_GAIN = 0.3
MAX_TURN_RAD = 0.08  # per control step (1.6 rad/s): faster turns saturate the wrist torques
MAX_LEAD_M = 0.08  # the command stays this close to the hand: a blocked hand pushes with bounded force
# A move ends early once it stops making progress (blocked, or out of reach): motion.PROGRESS_RULE.
GRIP_MAX_STEPS = 30
GRIP_TOLERANCE_M = 0.001
GRIP_SETTLED_M = 1e-4  # per step, for GRIP_SETTLED_STEPS steps: closed on something or at the end
GRIP_SETTLED_STEPS = 3
# Panda jaw: two slide joints (0..0.04 and -0.04..0) under position servos (kp 1000, force limit
# 20 N). The joint opening q1 - q2 equals the pad-to-pad gap to within 0.5 mm.
FINGER_TRAVEL_M = 0.04
JAW_OPEN_M = 2 * FINGER_TRAVEL_M
VISUAL_GEOM_GROUPS = (0, 1, 0, 0, 0, 0)  # robosuite: 0 collision, 1 visual, 2 eef-target markers

DESCRIPTOR = Descriptor(
    name="robosuite",
    implementation="worker.backends.robosuite:RobosuiteBackend",
    demonstrator="worker.demos.robosuite_scripted:demonstrate",
    env_type=1,  # robomimic's EnvType.ROBOSUITE_TYPE
    control_period=1.0 / CONTROL_FREQ,
    demo_cameras=("agentview", "robot0_eye_in_hand"),
    task_demo_cameras={"TwoArmHandover": ("agentview", "robot0_eye_in_hand", "robot1_eye_in_hand")},
    scene_camera="frontview",
    visual_geom_groups=VISUAL_GEOM_GROUPS,
    packages=("mujoco", "robosuite", "numpy"),
    limits={
        "move": PROGRESS_RULE,
        "act": "act(action) is absolute: per arm (robot0 first) the tool's target x, y, z (m) and rotation as an "
               "axis-angle vector (rad), both in robot0's base frame as eef() reports them, then the gripper "
               "command (-1 opens, +1 closes, 0 holds), for one 50 ms step; the pose is held afterwards.",
        "workspace": "each Panda reaches about 0.85 m from its shoulder, which is 0.33 m above its base; "
                     "robot0's base is the origin of the frame",
        "jaw_m": [0.0, 0.08],
        "joints_rad": {"joint1": [-2.9, 2.9], "joint2": [-1.76, 1.76], "joint3": [-2.9, 2.9],
                       "joint4": [-3.07, -0.07], "joint5": [-2.9, 2.9], "joint6": [-0.02, 3.75],
                       "joint7": [-2.9, 2.9]},
        "by_env": {"TwoArmHandover": {
            "workspace": "each Panda reaches about 0.85 m from its shoulder, 0.33 m above its base; robot1's base "
                         "sits at (0, 1.20, 0) in robot0's base frame, facing the same way (its hand starts near "
                         "(0.44, 1.20, 0.09))"}},
    },
    act_poses=True,
    # what env.step takes from our backend, and so what our demonstrator records: absolute world-frame poses
    demo_controller={"type": "OSC_POSE", "input_type": "absolute", "input_ref_frame": "world"},
)


def _controller_config() -> dict:
    """The composite BASIC controller with the arm's OSC_POSE taking absolute world-frame poses."""
    config = load_composite_controller_config(controller="BASIC", robot="Panda")
    arm = dict(config["body_parts"]["right"])
    # robosuite 1.5.2 neither scales nor clips absolute inputs on env.step, but the limits are what
    # env.action_spec reports (and a wrapper may clip to it): widen them to cover any absolute pose.
    arm.update(input_type="absolute", input_ref_frame="world",
               input_max=100.0, input_min=-100.0, output_max=100.0, output_min=-100.0)
    config["body_parts"] = {"right": arm}  # the Panda has no torso, head, base or legs to configure
    return config


def _samplers(sampler):
    """A placement sampler and, through composite samplers, every sampler inside it."""
    yield sampler
    for child in getattr(sampler, "samplers", {}).values():
        yield from _samplers(child)


class RobosuiteBackend(BaseFrame, Backend):
    descriptor = DESCRIPTOR
    control_period = DESCRIPTOR.control_period

    def __init__(self, env_name: str, seed: int, *, horizon: int, cameras: list[str], scene: dict):
        if env_name not in TASKS:
            raise ValueError(f"unknown robosuite task {env_name!r}; known: {', '.join(TASKS)}")
        unknown = sorted(set(scene) - {"layout"})
        if unknown:
            raise ValueError(f"unknown robosuite scene overrides {unknown}; known: ['layout']")
        layout = scene.get("layout")
        if layout is not None and layout not in LAYOUTS:
            raise ValueError(f"unknown layout {layout!r}; known: {', '.join(LAYOUTS)}")
        missing = [cam for cam in cameras if cam not in CAMERAS[env_name]]
        if missing:
            raise ValueError(f"{env_name} has no camera {missing}; it has {', '.join(CAMERAS[env_name])}")
        super().__init__(horizon=horizon, cameras=cameras)
        self.env_name, self.seed, self.layout = env_name, seed, layout

        kwargs = dict(TASKS[env_name])
        if layout == "pos" and env_name == "PickPlaceCan":
            dx, dy = LAYOUT_SHIFTS_M[env_name]
            x, y, z = inspect.signature(PickPlace.__init__).parameters["bin1_pos"].default
            kwargs["bin1_pos"] = (x + dx, y + dy, z)
        # A fresh env per backend: robosuite draws the layout from env.rng (shared by its placement
        # samplers and the robots' joint noise), so one seed gives one layout on every construction.
        self.env = robosuite.make(
            env_name, controller_configs=_controller_config(),
            has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False,
            control_freq=CONTROL_FREQ, horizon=horizon, hard_reset=False, ignore_done=True, seed=seed,
            **kwargs,
        )
        self._ranges = []  # (sampler, default x and y ranges, the layout's): the constructor drew with the defaults
        if layout == "pos" and env_name != "PickPlaceCan":
            dx, dy = LAYOUT_SHIFTS_M[env_name]
            for sampler in _samplers(self.env.placement_initializer):
                if hasattr(sampler, "x_range"):
                    self._ranges.append((sampler, (sampler.x_range, sampler.y_range),
                                         ([v + dx for v in sampler.x_range], [v + dy for v in sampler.y_range])))
            self._use_ranges(1)
        self.env.reset()  # make() leaves positions uncomputed (no mj_forward); this also applies the layout
        self.model, self.data = self.env.sim.model._model, self.env.sim.data._data

        # Our arms: (robot, its single arm) pairs, in the env's action order.
        self._parts = []
        offset = 0
        for robot in self.env.robots:
            for arm in robot.arms:
                gripper = robot.gripper[arm]
                if not isinstance(gripper, PandaGripper):
                    raise ValueError(f"{env_name}: only Panda grippers are supported, got {type(gripper).__name__}")
                split = robot.composite_controller._action_split_indexes
                self._parts.append({
                    "robot": robot,
                    "gripper": gripper,
                    "site": gripper.important_sites["grip_site"],
                    "joints": list(gripper.joints),
                    "actuators": list(gripper.actuators),
                    "arm_slice": slice(offset + split[arm][0], offset + split[arm][1]),
                    "grip_slice": slice(offset + split[f"{arm}_gripper"][0], offset + split[f"{arm}_gripper"][1]),
                })
            offset += robot.action_dim
        self.action_dim = int(self.env.action_dim)
        self.arms = ("right",) if len(self._parts) == 1 else tuple(f"robot{i}" for i in range(len(self._parts)))
        self.base_body = f"{self.env.robots[0].robot_model.naming_prefix}base"
        # The pose each arm holds while it is not the one moving (world frame).
        self._hold = [self._world_pose(i) for i in range(len(self._parts))]
        self._rig: CameraRig | None = None
        self._state_rigs: dict[int, CameraRig] = {}  # render_state's, by image size
        self._model_file: str | None = None  # the MJCF loaded now, once asked for (render_state)

    @property
    def resettable(self) -> bool:
        return self.env_name not in MODEL_FROM_SEED and self._model_file is None

    def reset(self, seed: int, horizon: int) -> None:
        """A fresh build draws from env.rng (which the placement samplers and the robots' joint noise share)
        twice: in robosuite's constructor, with the samplers' default ranges, and in our first env.reset().
        The generator is reseeded in place, and the same two draws are made."""
        if not self.resettable:
            raise NotImplementedError(f"{self.env_name} is rebuilt for every episode")
        self.env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
        self._use_ranges(0)
        self.env.reset()
        self._use_ranges(1)
        self.env.horizon = horizon
        self.env.reset()
        self._new_episode(horizon)
        self.seed = seed
        self._hold = [self._world_pose(i) for i in range(len(self._parts))]

    def _use_ranges(self, which: int) -> None:
        for sampler, *ranges in self._ranges:
            sampler.x_range, sampler.y_range = (list(r) for r in ranges[which])

    # --- frames --------------------------------------------------------------------------------
    def _world_pose(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        site = self.data.site(self._parts[i]["site"])
        return site.xpos.copy(), site.xmat.reshape(3, 3).copy()

    # --- sensing -------------------------------------------------------------------------------
    def capture(self, cam: str) -> dict:
        self.check_camera(cam)
        if self._rig is None:
            self._rig = CameraRig(self.model, self.data, base_body=self.base_body, size=256)
            # robosuite overlays coarse collision geoms (group 0) on its visual meshes (group 1) and keeps
            # eef-target markers in group 2; its sites are markers too (grip site, its 1 m long cylinder),
            # hidden by alpha 0 but still drawn into depth and segmentation. Draw the visual geoms only.
            self._rig.renderer.option.geomgroup[:] = VISUAL_GEOM_GROUPS
            self._rig.renderer.option.sitegroup[:] = 0
        return self._rig.capture(cam)

    def eef(self, arm=None) -> dict:
        pos, R = self._to_base(*self._world_pose(self.arm_index(arm)))
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R.flatten())
        return {"pos": pos, "quat": quat}

    def tool_rotation(self, arm=None) -> np.ndarray:
        return self._to_base(*self._world_pose(self.arm_index(arm)))[1]

    def _jaw_width(self, i: int) -> float:
        q1, q2 = (float(self.data.joint(name).qpos[0]) for name in self._parts[i]["joints"])
        return q1 - q2

    def gripper(self, arm=None) -> dict:
        i = self.arm_index(arm)
        # Each finger's servo force towards its current target, computed from the target itself (robosuite
        # writes data.ctrl only inside a step). Finger 1 closes towards -q, finger 2 towards +q.
        levels = np.resize(np.asarray(self._parts[i]["gripper"].current_action, dtype=float), 2)  # [0.] at reset
        squeeze = []
        for name, joint, level, closing in zip(self._parts[i]["actuators"], self._parts[i]["joints"], levels, (-1, 1)):
            actuator = self.model.actuator(name)
            low, high = actuator.ctrlrange
            target = (low + high) / 2 + (high - low) / 2 * level  # robosuite's mapping of the action
            force = actuator.gainprm[0] * (target - float(self.data.joint(joint).qpos[0]))
            squeeze.append(min(max(closing * force, 0.0), actuator.forcerange[1]) / actuator.forcerange[1])
        return {"width": self._jaw_width(i), "effort": float(np.mean(squeeze))}

    # --- acting --------------------------------------------------------------------------------
    def move(self, xyz, R=None, arm=None) -> float:
        i = self.arm_index(arm)
        if R is not None:
            R = np.asarray(R, dtype=float)
            if R.shape != (3, 3):
                raise ValueError("R must be a 3x3 rotation matrix (in the robot base frame) or None")
            R = Rotation.from_matrix(R).as_matrix()  # nearest proper rotation
        goal_pos = self._to_world(target_point(xyz))[0]
        goal_rot = self._hold[i][1] if R is None else self._to_world(np.zeros(3), R)[1]
        cmd_pos, cmd_rot = self._world_pose(i)[0], self._hold[i][1]
        progress = Progress()
        for _ in range(MOVE_MAX_STEPS):
            pos, rot = self._world_pose(i)
            pos_err, ang_err = float(np.linalg.norm(goal_pos - pos)), angle_between(goal_rot, rot)
            if pos_err < MOVE_TOLERANCE_M and (R is None or ang_err < ROTATION_TOLERANCE_RAD):
                break
            if progress.stalled(pos_err, ang_err if R is not None else 0.0):
                break
            remaining = float(np.linalg.norm(goal_pos - cmd_pos))
            cmd_pos = step_toward(cmd_pos, goal_pos, min(MAX_SPEED_M, max(RAMP_GAIN * remaining, MIN_SPEED_M)))
            cmd_pos = pos + clip_norm(cmd_pos - pos, MAX_LEAD_M)
            cmd_rot = turn_toward(cmd_rot, goal_rot, MAX_TURN_RAD)
            self._advance(lambda: self._step({i: (cmd_pos, cmd_rot)}))
        pos, rot = self._world_pose(i)
        residual = float(np.linalg.norm(goal_pos - pos))
        # Hold the target once reached; else hold where the hand stopped (no straining at a wall).
        self._hold[i] = (goal_pos, goal_rot) if residual < MOVE_TOLERANCE_M else (pos, rot)
        return residual

    def grip(self, w: float, arm=None) -> float:
        i = self.arm_index(arm)
        # Each finger's servo target is w/2 from the centre (0 closes fully, squeezing with up to 20 N);
        # robosuite's gripper action only ramps this target by sign, so the target is set directly.
        level = float(np.clip(w / JAW_OPEN_M, 0.0, 1.0)) * 2.0 - 1.0
        self._parts[i]["gripper"].current_action = np.array([level, -level])
        previous, settled = self._jaw_width(i), 0
        for _ in range(GRIP_MAX_STEPS):
            if abs(self._jaw_width(i) - w) < GRIP_TOLERANCE_M:
                break
            self._advance(lambda: self._step({}))
            width = self._jaw_width(i)
            settled = settled + 1 if abs(width - previous) < GRIP_SETTLED_M else 0
            previous = width
            if settled >= GRIP_SETTLED_STEPS:
                break
        return self._jaw_width(i)

    def act(self, action: list[float]) -> None:
        """One control step (1/20 s) of the env's own action layout, with absolute poses.

        Per arm, in the env's order (robot0 first), 7 numbers: x, y, z of the tool (grip site) in
        metres and its rotation as an axis-angle vector (radians), both in robot0's base frame like
        every pose of this API, then the gripper: -1 opens, +1 closes, 0 holds (robosuite moves the jaw
        target a fifth of its travel per step in the sign's direction). Single-arm tasks take 7
        numbers, TwoArmHandover 14. The commanded poses are held afterwards.
        """
        if len(action) != self.action_dim:
            raise ValueError(
                f"{self.env_name}'s action has {self.action_dim} numbers: per arm x, y, z (m), an axis-angle "
                f"rotation (rad), both in robot0's base frame, and a gripper command (-1 open .. +1 close); "
                f"got {len(action)}"
            )
        action = np.asarray(action, dtype=float)
        commands = {}
        for i, part in enumerate(self._parts):
            block = action[part["arm_slice"]]
            commands[i] = self._to_world(block[:3], Rotation.from_rotvec(block[3:6]).as_matrix())
            self._hold[i] = commands[i]
        grips = {i: action[part["grip_slice"]] for i, part in enumerate(self._parts)}
        self._advance(lambda: self._step(commands, grips))

    def _step(self, commands: dict, grips: dict | None = None) -> bool:
        """One env.step: arms in `commands` go to their (world pos, world R), the others hold."""
        action = np.zeros(self.action_dim)
        for i, part in enumerate(self._parts):
            pos, rot = commands.get(i, self._hold[i])
            action[part["arm_slice"]] = np.concatenate([pos, Rotation.from_matrix(rot).as_rotvec()])
            if grips is not None:
                action[part["grip_slice"]] = grips[i]  # else 0: the jaw target stays where grip() put it
        self._before_step(action)
        self.env.step(action)
        return bool(self.env._check_success())

    # --- recorded states -------------------------------------------------------------------------
    def load_state(self, state: np.ndarray, model_file: str | None = None) -> None:
        """Put the sim in a recorded flat state (robosuite's flattened MjSimState: time, qpos, qvel). A
        model_file (the demonstration's MJCF, as robomimic files keep it per demo) that is not the model
        loaded now is loaded first, the way robosuite's playback does it: objects are sized per episode,
        so a state only fits its own model."""
        if model_file is not None and model_file != self._loaded_model_file():
            # robosuite's own playback: asset paths re-rooted at this robosuite, then a deterministic reset
            self.env.reset_from_xml_string(self.env.edit_model_xml(model_file))
            self._model_file = model_file
            self.model, self.data = self.env.sim.model._model, self.env.sim.data._data
            self._hold = [self._world_pose(i) for i in range(len(self._parts))]
            self._rig = None
            self._state_rigs.clear()
        state = np.asarray(state, dtype=np.float64)
        expected = 1 + self.model.nq + self.model.nv
        if state.shape != (expected,):
            raise ValueError(f"a state of this {self.env_name} model has {expected} numbers (time, qpos, qvel), "
                             f"not {state.size}: is it from another model? give its model_file")
        self.env.sim.set_state_from_flattened(state)
        self.env.sim.forward()

    def render_state(self, state: np.ndarray, cameras: list[str], size: int, model_file: str | None = None) -> dict:
        self.load_state(state, model_file)
        missing = [cam for cam in cameras if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, cam) < 0]
        if missing:
            raise ValueError(f"{self.env_name} has no camera {missing}; it has {', '.join(CAMERAS[self.env_name])}")
        rig = self._state_rigs.get(size)
        if rig is None:
            rig = self._state_rigs[size] = CameraRig(self.model, self.data, base_body=self.base_body, size=size)
            rig.renderer.option.geomgroup[:] = VISUAL_GEOM_GROUPS  # as capture() draws them
            rig.renderer.option.sitegroup[:] = 0
        return {cam: rig.rgb(cam) for cam in cameras}

    def robot_observation(self) -> dict[str, np.ndarray]:
        obs = {}
        for i, part in enumerate(self._parts):
            eef = self.eef(i)
            obs[f"robot{i}_eef_pos"], obs[f"robot{i}_eef_quat"] = eef["pos"], eef["quat"]
            obs[f"robot{i}_gripper_qpos"] = np.array([self.data.joint(j).qpos[0] for j in part["joints"]])
            obs[f"robot{i}_joint_pos"] = self.data.qpos[part["robot"]._ref_arm_joint_pos_indexes].copy()
        return obs

    def _loaded_model_file(self) -> str:
        if self._model_file is None:
            self._model_file = self.env.sim.model.get_xml()
        return self._model_file

    def close(self) -> None:
        if self._rig is not None:
            self._rig.close()
            self._rig = None
        for rig in self._state_rigs.values():
            rig.close()
        self._state_rigs.clear()
        self.env.close()
