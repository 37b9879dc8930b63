"""Reading demonstrations from robomimic / LIBERO HDF5 files, whichever key spellings they use, into the
API's own terms: each arm's tool position in robot0's base frame and its rotation as (w, x, y, z) there,
as `api.eef()` reports them, the jaw width as `api.gripper()` reports it, and images upright (row 0 at
the top, as `api.capture()` returns them). Which conversions a file needs depends on who wrote it
(worker/distill/producers.py); a file whose images' orientation it cannot tell is refused.

Only the robot's own signals are read: object poses and other observation keys are never looked at,
and the flat simulator states are kept only to replay where a file has no images or no robot
observations (worker/distill/render.py).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from worker import backends
from worker.distill.frames import Model, ModelError, matrix_to_wxyz
from worker.distill.producers import IMAGE_CONVENTIONS, Producer, identify

# robomimic spellings first, then LIBERO's.
EEF_POS = ("{arm}_eef_pos", "ee_pos")
EEF_QUAT = ("{arm}_eef_quat", "ee_ori")
GRIPPER_QPOS = ("{arm}_gripper_qpos", "gripper_states")
JOINT_POS = ("{arm}_joint_pos", "joint_states")
IMAGE_SUFFIXES = ("_image", "_rgb")


class DemoFileError(ValueError):
    """The file is not a demonstration file we can read; the message says what is wrong."""


@dataclass
class ArmSignals:
    eef_pos: np.ndarray  # (T, 3) metres, the grip site in robot0's base frame
    eef_quat: np.ndarray | None  # (T, 4) (w, x, y, z), the grip site's rotation in robot0's base frame
    gripper_width: np.ndarray | None  # (T,) metres
    joints: np.ndarray | None  # (T, J) radians


@dataclass
class Demo:
    key: str
    actions: np.ndarray  # (T, A)
    arms: dict[str, ArmSignals]
    images: dict[str, np.ndarray]  # camera -> (T, H, W, 3) uint8, upright
    states: np.ndarray | None  # (T, S) flat simulator states (for rendering only)
    model_file: str | None

    @property
    def length(self) -> int:
        return len(self.actions)


@dataclass
class DemoFile:
    backend: str
    env_name: str
    instruction: str
    control_period: float
    producer: Producer | None = None
    declared_backend: str | None = None  # the simulator the file itself names, if it names one
    task_file: str | None = None  # the task file a LIBERO file names (its BDDL file's name)
    demos: list[Demo] = field(default_factory=list)


def read(path: Path, *, backend: str | None = None, instruction: str | None = None) -> DemoFile:
    try:
        handle = h5py.File(path, "r")
    except OSError as exc:
        raise DemoFileError(f"not an HDF5 file, or a truncated one ({exc})") from None
    with handle:
        if "data" not in handle:
            raise DemoFileError("no 'data' group: not in the robomimic/LIBERO layout")
        data = handle["data"]
        env_args = _json_attr(data, "env_args")
        problem = _json_attr(data, "problem_info")
        # LIBERO's files say robosuite (env_type 1) like robosuite's own: they are told apart by what only
        # LIBERO writes (its task file's name, its problem's name, a libero_* environment)
        env_type = env_args.get("type", env_args.get("env_type"))  # robomimic's key is `type`; ours was env_type
        libero = _libero(data, env_args, problem) if env_type in (None, 1) else None
        declared = problem.get("backend") or libero or getattr(backends.by_env_type(env_type), "name", None)
        producer = identify(data, env_args, problem, libero is not None)
        backend = backend or declared
        if backend == "libero" and backend not in backends.available():
            raise DemoFileError("a LIBERO demonstration file: it is read in the LIBERO worker environment "
                                "(.venv-libero), where the libero backend is installed")
        if backend not in backends.available():
            raise DemoFileError("cannot tell the simulator of this file: give its task")
        env_name = env_args.get("env_name") or _text(data.attrs.get("env", ""))
        demo_keys = sorted((k for k in data if k.startswith("demo")), key=_demo_number)
        if not demo_keys:
            raise DemoFileError("the file holds no demo_* groups")
        control_freq = env_args.get("env_kwargs", {}).get("control_freq")
        return DemoFile(
            backend=backend,
            env_name=env_name,
            instruction=instruction or problem.get("language_instruction", ""),
            control_period=1.0 / control_freq if control_freq else backends.descriptor(backend).control_period,
            producer=producer, declared_backend=declared, task_file=_task_file(data, env_args, producer),
            demos=[_demo(data[k], k, backend, producer) for k in demo_keys],
        )


def _libero(data, env_args: dict, problem: dict) -> str | None:
    env_name = str(env_args.get("env_name") or _text(data.attrs.get("env", "")))
    if "bddl_file_name" in data.attrs or "problem_name" in problem or env_name.lower().startswith("libero"):
        return "libero"
    return None


def _task_file(data, env_args: dict, producer: Producer) -> str | None:
    if producer.name != "libero":
        return None
    named = data.attrs.get("bddl_file_name") or env_args.get("bddl_file")
    return Path(_text(named).replace("\\", "/")).name if named is not None else None


def _demo_number(key: str) -> int:
    digits = "".join(c for c in key if c.isdigit())
    return int(digits) if digits else -1


def _json_attr(group, name: str) -> dict:
    raw = group.attrs.get(name)
    if raw is None:
        return {}
    try:
        value = json.loads(_text(raw))
    except json.JSONDecodeError:
        raise DemoFileError(f"attribute {name!r} is not JSON") from None
    return value if isinstance(value, dict) else {}


def _text(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _demo(group, key: str, backend: str, producer: Producer) -> Demo:
    if "actions" not in group:
        raise DemoFileError(f"{key} has no actions")
    actions = np.asarray(group["actions"], dtype=np.float64)
    if actions.ndim != 2 or len(actions) < 2:
        raise DemoFileError(f"{key}: actions must be a (T, A) array with T >= 2")
    obs = group.get("obs")
    arms = arm_signals(obs, len(actions), backend) if obs is not None else {}
    states = np.asarray(group["states"], dtype=np.float64) if "states" in group else None
    if not arms and states is None:
        raise DemoFileError(f"{key} has neither robot observations nor states")
    images = _images(obs, len(actions), producer, key) if obs is not None else {}
    model = group.attrs.get("model_file")
    model = _text(model) if model is not None else None
    if producer.name in ("robomimic", "libero") and arms:
        _world_to_api(obs, arms, model, key)
    return Demo(key=key, actions=actions, arms=arms, images=images, states=states, model_file=model)


def _world_to_api(obs, arms: dict[str, ArmSignals], model_file: str | None, key: str) -> None:
    """robosuite's, robomimic's and LIBERO's observations are world-frame: the grip site's position, and the
    hand body's rotation ((x, y, z, w), or an axis-angle vector in LIBERO's ee_ori) unless the file keeps
    the grip site's own (robot*_eef_quat_site). Moved to robot0's base frame, whose pose in that world is
    the demonstration's MJCF's robot0_base body, and turned from the hand to the grip site."""
    try:
        model = Model(model_file)
        base = model.world_pose("robot0_base")
        for index, (arm, signals) in enumerate(sorted(arms.items())):
            signals.eef_pos = (signals.eef_pos - base.pos) @ base.R  # R^T (p - t), row by row
            world = _world_rotation(obs, arm, index, model, len(signals.eef_pos))
            signals.eef_quat = None if world is None else matrix_to_wxyz(base.R.T @ world)
    except ModelError as exc:
        raise DemoFileError(f"{key}: its poses are in the world frame, and {exc}") from None


def _world_rotation(obs, arm: str, index: int, model: Model, length: int) -> np.ndarray | None:
    from scipy.spatial.transform import Rotation

    site = _find(obs, (f"{arm}_eef_quat_site",), arm, length)
    if site is not None:
        return Rotation.from_quat(site).as_matrix()
    hand = _find(obs, EEF_QUAT if index == 0 else EEF_QUAT[:1], arm, length)
    if hand is None:
        return None
    if hand.shape[1] not in (3, 4):
        raise DemoFileError(f"{arm}'s hand rotation has {hand.shape[1]} numbers, neither an axis-angle vector nor a quaternion")
    rotation = Rotation.from_rotvec(hand) if hand.shape[1] == 3 else Rotation.from_quat(hand)  # scipy's is (x, y, z, w)
    return rotation.as_matrix() @ model.site_in_body(f"{arm}_right_hand", "grip_site").R


def _find(obs, spellings: tuple[str, ...], arm: str, length: int) -> np.ndarray | None:
    for spelling in spellings:
        name = spelling.format(arm=arm)
        if name in obs:
            array = np.asarray(obs[name], dtype=np.float64)
            if len(array) != length:
                raise DemoFileError(f"obs/{name} has {len(array)} steps, actions have {length}")
            return array
    return None


def arm_signals(obs, length: int, backend: str) -> dict[str, ArmSignals]:
    """Each arm's signals from robomimic/LIBERO observation keys (an obs group, or a dict of arrays)."""
    arms = {}
    for index in range(2):
        arm = f"robot{index}"
        spellings = EEF_POS if index == 0 else EEF_POS[:1]  # LIBERO's unprefixed keys are one arm
        eef_pos = _find(obs, spellings, arm, length)
        if eef_pos is None:
            continue
        qpos = _find(obs, GRIPPER_QPOS if index == 0 else GRIPPER_QPOS[:1], arm, length)
        arms[arm] = ArmSignals(
            eef_pos=eef_pos[:, :3],
            eef_quat=_find(obs, EEF_QUAT if index == 0 else EEF_QUAT[:1], arm, length),
            gripper_width=backends.descriptor(backend).jaw_width(qpos) if qpos is not None else None,
            joints=_find(obs, JOINT_POS if index == 0 else JOINT_POS[:1], arm, length),
        )
    return arms


def _images(obs, length: int, producer: Producer, key: str) -> dict[str, np.ndarray]:
    images = {}
    for name in sorted(obs):
        suffix = next((s for s in IMAGE_SUFFIXES if name.endswith(s)), None)
        if suffix is None or "depth" in name:
            continue
        array = obs[name]
        if array.ndim != 4 or array.shape[-1] != 3 or len(array) != length:
            raise DemoFileError(f"obs/{name} is not a (T, H, W, 3) image stream of {length} steps")
        if producer.image_convention not in IMAGE_CONVENTIONS:
            raise DemoFileError(
                f"{key}: cannot tell whether obs/{name} is stored upright or bottom row first: the file says "
                f"macros_image_convention {producer.image_convention!r}, and a {producer.name} file has no known "
                "convention; give the attribute ('opengl': bottom row first, 'opencv': upright)")
        frames = np.asarray(array, dtype=np.uint8)
        images[name[: -len(suffix)]] = np.ascontiguousarray(frames[:, ::-1] if IMAGE_CONVENTIONS[producer.image_convention]
                                                            else frames)
    return images
