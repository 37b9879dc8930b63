"""A demonstration's actions as the `api.act()` commands that reproduce them.

Meta-World has one action space, which act() takes as it is. The robosuite-family backends' act() takes,
per arm, an absolute tool pose in robot0's base frame (x, y, z in metres, an axis-angle rotation in
radians) and the gripper command; a file's actions are whatever its arm controller took, which the file
declares (robomimic's env_args, robosuite's env_info, LIBERO's env_args: `controller_configs`):
- OSC_POSE with absolute inputs (in the world frame, or in the arm's base frame): moved to robot0's base;
- OSC_POSE with delta inputs (robosuite's default, and robomimic's and LIBERO's datasets): the goal the
  controller formed from the delta, scaled as it scales it, relative to the tool pose the step began at:
  goal position = tool position + delta, goal rotation = R(delta) @ tool rotation (the "achieved" goal
  update robosuite uses unless told otherwise); the tool pose is the pack's own (API terms).
Anything else (another controller, variable impedance, cumulative "desired" goals) is left out, with the
reason. The rig's teleoperated recordings command joints and jaw widths: their rows are the recorded tool
pose one step later and the jaw width (reached_poses). The gripper component is passed on: robosuite's
gripper takes -1 open .. +1 close as act() does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from worker.distill.frames import Model, ModelError, wxyz_to_matrix

POSE_BLOCK = 7  # per arm: x, y, z, rx, ry, rz, grip
GRIP = "grip: -1 opens, +1 closes, 0 holds the jaw"  # the last of an arm's components: robosuite's grip command
JAW_WIDTH = "jaw: the jaw width commanded, metres"  # or the rig's jaw width


@dataclass(frozen=True)
class OscPose:
    delta: bool
    frame: str  # "world" or "base" (the arm's own base)
    input_max: np.ndarray
    input_min: np.ndarray
    output_max: np.ndarray
    output_min: np.ndarray

    def scale(self, action: np.ndarray) -> np.ndarray:
        """robosuite's Controller.scale_action."""
        scale = np.abs(self.output_max - self.output_min) / np.abs(self.input_max - self.input_min)
        clipped = np.clip(action, self.input_min, self.input_max)
        return (clipped - (self.input_max + self.input_min) / 2) * scale + (self.output_max + self.output_min) / 2


class Unmapped(ValueError):
    """The file's actions cannot be expressed as act() commands; the message is the reason."""


def arm_controller(config: dict | None) -> OscPose:
    """The arm controller a file declares, robosuite <= 1.4's flat form or 1.5's composite form."""
    if not isinstance(config, dict):
        raise Unmapped("the file does not say which controller its actions command (no controller_configs)")
    part = config
    if "body_parts" in config:  # robosuite 1.5's composite controllers
        parts = config["body_parts"]
        parts = parts.get("arms", parts) if isinstance(parts, dict) else {}
        part = parts.get("right") if isinstance(parts, dict) else None
        if not isinstance(part, dict):
            raise Unmapped("the file's composite controller has no right-arm part")
    kind = part.get("type")
    if kind != "OSC_POSE":
        raise Unmapped(f"the arm's controller is {kind}, whose commands api.act() does not take")
    if part.get("impedance_mode", "fixed") != "fixed":
        raise Unmapped("the arm's controller sets its own gains each step (variable impedance)")
    if part.get("goal_update_mode", "achieved") != "achieved":
        raise Unmapped("the arm's controller accumulates its goals (goal_update_mode desired)")
    if "input_type" in part:  # robosuite 1.5
        delta, frame = part["input_type"] == "delta", part.get("input_ref_frame", "base")
    else:  # robosuite <= 1.4: control_delta, in the world frame
        delta, frame = bool(part.get("control_delta", True)), "world"
    if frame not in ("world", "base"):
        raise Unmapped(f"the arm's controller takes inputs in the {frame!r} frame")
    vector = lambda key, default: np.resize(np.asarray(part.get(key, default), dtype=np.float64), 6)  # noqa: E731
    return OscPose(delta, frame, vector("input_max", 1.0), vector("input_min", -1.0),
                   vector("output_max", [0.05] * 3 + [0.5] * 3), vector("output_min", [-0.05] * 3 + [-0.5] * 3))


def to_act(actions: np.ndarray, arms: dict, controller: OscPose, model_file: str | None) -> np.ndarray:
    """The act() rows (T, 7 per arm) for a file's OSC_POSE actions; `arms` are the pack's signals per arm
    (API terms: robot0's base frame, (w, x, y, z)). Raises Unmapped."""
    names = sorted(arms)
    if actions.shape[1] != POSE_BLOCK * len(names):
        raise Unmapped(f"the file's actions have {actions.shape[1]} components, not {POSE_BLOCK} per arm")
    try:
        model = Model(model_file)
        base0 = model.world_pose("robot0_base").R
        frames = [base0.T @ (model.world_pose(f"{arm}_base").R if controller.frame == "base" else np.eye(3))
                  for arm in names]  # each arm's input frame, seen from robot0's base
    except ModelError as exc:
        raise Unmapped(f"the robots' frames are not known: {exc}") from None
    out = np.empty_like(actions)
    for i, (arm, M) in enumerate(zip(names, frames)):
        block = actions[:, POSE_BLOCK * i:POSE_BLOCK * (i + 1)]
        signals = arms[arm]
        if controller.delta:
            if signals.eef_quat is None:
                raise Unmapped(f"{arm}'s tool rotation is not known, which its delta commands turn")
            step = controller.scale(block[:, :6])
            turns = Rotation.from_rotvec(step[:, 3:]).as_matrix()
            position = signals.eef_pos + step[:, :3] @ M.T
            rotation = M @ turns @ M.T @ wxyz_to_matrix(signals.eef_quat)
        else:
            position = block[:, :3] @ M.T + _origin(model, arm, controller, base0)
            rotation = M @ Rotation.from_rotvec(block[:, 3:6]).as_matrix()
        out[:, POSE_BLOCK * i:POSE_BLOCK * i + 3] = position
        out[:, POSE_BLOCK * i + 3:POSE_BLOCK * i + 6] = Rotation.from_matrix(rotation).as_rotvec()
        out[:, POSE_BLOCK * i + 6] = block[:, 6]
    return out


def _origin(model: Model, arm: str, controller: OscPose, base0: np.ndarray) -> np.ndarray:
    """Where an absolute input's origin lies in robot0's base frame."""
    origin = model.world_pose(f"{arm}_base" if controller.frame == "base" else "robot0_base").pos
    if controller.frame == "world":
        return -base0.T @ origin
    return base0.T @ (origin - model.world_pose("robot0_base").pos)


def for_pack(backend: str, producer, actions: np.ndarray, arms: dict, model_file: str | None,
             control_period: float) -> tuple[np.ndarray | None, dict]:
    """The act() rows a pack ships and pack.json's description of them, or (None, the reason they are left out)."""
    from worker.backends import descriptor

    described = descriptor(backend)
    names = sorted(arms) or ["robot0"]
    if producer is not None and producer.jaw_widths:  # a teleoperated recording: joint commands
        return reached_poses(actions, arms, control_period, described.act_step_m)
    if not described.act_poses:
        components = list(described.action_components or [])
        if len(components) != actions.shape[1]:
            return None, {"omitted": f"the file's actions have {actions.shape[1]} components; this backend's act() "
                                     f"takes {len(components)}", "control_period_s": round(control_period, 6)}
        return actions, _described(actions, components, control_period, "the file's own actions, which act() takes as they are")
    controller = producer.controller if producer is not None and producer.controller is not None else \
        (described.demo_controller if producer is None or producer.name == "encore" else None)
    try:
        parsed = arm_controller(controller)
        commands = to_act(actions, arms, parsed, model_file)
    except Unmapped as exc:
        return None, {"omitted": f"the demonstration's actions are not expressed as act() commands: {exc}",
                      "control_period_s": round(control_period, 6)}
    source = (f"converted from the file's OSC_POSE {'delta' if parsed.delta else 'absolute'} commands "
              f"({parsed.frame} frame)")
    return commands, _described(commands, pose_components(names), control_period, source)


def reached_poses(actions: np.ndarray, arms: dict, control_period: float,
                  max_step: float | None = None) -> tuple[np.ndarray | None, dict]:
    """The act() rows of a recording whose actions command joints and a jaw width (the rig's teleoperation,
    worker/rig/record.py). act() takes tool poses, so each row is the tool pose the arm was recorded at one
    step later (where the step's joint command took it; the last row holds the last pose) with the step's
    jaw width command: the rig's act() form, per arm x, y, z, an axis-angle rotation (robot0's base frame)
    and the jaw width (m). With `max_step` (the backend's act_step_m), a step that moved a tool farther is
    split into equal ones (within_steps)."""
    names = sorted(arms)
    period = round(control_period, 6)
    if not names or actions.shape[1] != POSE_BLOCK * len(names):
        return None, {"omitted": f"the file's actions have {actions.shape[1]} components, not six joints and a jaw "
                                 f"width for each of its {len(names)} arms", "control_period_s": period}
    if any(arms[arm].eef_quat is None for arm in names):
        return None, {"omitted": "the file records no tool rotation, which act()'s poses need", "control_period_s": period}
    recorded = actions.copy()  # each step's recorded tool pose, and its jaw width command
    for i, arm in enumerate(names):
        block = POSE_BLOCK * i
        recorded[:, block:block + 3] = arms[arm].eef_pos
        recorded[:, block + 3:block + 6] = Rotation.from_matrix(wxyz_to_matrix(arms[arm].eef_quat)).as_rotvec()
    out = recorded[np.minimum(np.arange(len(actions)) + 1, len(actions) - 1)]
    jaws = np.arange(POSE_BLOCK - 1, actions.shape[1], POSE_BLOCK)
    out[:, jaws] = actions[:, jaws]
    source = ("the tool pose each arm was recorded at one step later (the file's actions command joints, which "
              "act() does not take) and the step's jaw width command")
    if max_step is not None:
        split = within_steps(out, recorded[0], max_step)
        source += (f"; a step that moved a tool more than {max_step:.4f} m (the backend's act_step_m) is split "
                   f"into equal ones ({len(split) - len(out)} rows added)")
        out = split
    return out, _described(out, pose_components(names, JAW_WIDTH), control_period, source)


def within_steps(rows: np.ndarray, start: np.ndarray, max_step: float) -> np.ndarray:
    """Absolute pose rows (per arm x, y, z, an axis-angle rotation, a jaw) from the pose `start`, with each row
    that moves a tool farther than `max_step` from the one before split into equal steps: positions in a
    line, rotations slerped, the jaw held at the row's command."""
    split, before = [], start.reshape(-1, POSE_BLOCK)
    for row in rows:
        poses = row.reshape(-1, POSE_BLOCK)
        parts = max(1, int(np.ceil(np.linalg.norm(poses[:, :3] - before[:, :3], axis=1).max() / max_step)))
        turns = [Slerp([0.0, 1.0], Rotation.from_rotvec([a[3:6], b[3:6]])) for a, b in zip(before, poses)]
        for k in range(1, parts + 1):
            step = poses.copy()
            step[:, :3] = before[:, :3] + (k / parts) * (poses[:, :3] - before[:, :3])
            step[:, 3:6] = [turn(k / parts).as_rotvec() for turn in turns]
            split.append(step.reshape(-1))
        before = poses
    return np.array(split)


def pose_components(arms: list[str], jaw: str = GRIP) -> list[str]:
    parts = []
    for arm in arms:
        parts += [f"{arm} {axis}: tool position, metres, absolute, robot0 base frame" for axis in "xyz"]
        parts += [f"{arm} r{axis}: tool rotation as an axis-angle vector, radians, absolute, robot0 base frame"
                  for axis in "xyz"]
        parts.append(f"{arm} {jaw}")
    return parts


def _described(commands: np.ndarray, components: list[str], control_period: float, source: str) -> dict:
    return {"file": "actions.npy", "shape": list(commands.shape), "dtype": "float64", "components": components,
            "control_period_s": round(control_period, 6),
            "meaning": "each row is one api.act() call (one control step) that reproduces the demonstrated step; "
                       + source}
