"""Who wrote a demonstration file, and so in which frames and conventions its numbers and images are.

- encore: our demonstrators (`encore demos record`, worker/demos/hdf5.py; problem_info names the backend).
  Observations are already in the API's terms (robot0's base frame, (w, x, y, z), the grip site);
  images are stored bottom row first and say so (macros_image_convention "opengl").
- robomimic: robomimic's datasets (env_args with `type`, `env_name`, `env_kwargs`). robot0_eef_pos is the
  grip site in the world frame; robot0_eef_quat is the hand *body*'s rotation as (x, y, z, w), world
  frame (robosuite <= 1.5; robot0_eef_quat_site, where present, is the grip site's); images are stored
  upright (robomimic's EnvRobosuite turns robosuite's renders over before it records them).
- libero: LIBERO's datasets (bddl_file_name, problem_name, libero_* environments). obs/ee_pos is the grip
  site in the world frame, obs/ee_ori the hand body's rotation as an axis-angle vector (world frame);
  images are as macros_image_convention says (LIBERO writes it: "opengl", bottom row first).
- robosuite-tools: robosuite's collection tools (collect_human_demonstrations: env, env_info, states and
  actions only). Its signals and views are read back from the replayed states by the task's backend.
- encore-rig: our rig recorder (worker/rig/record.py: leader-follower teleoperation on the WidowX AI rig;
  problem_info's `recorder` is RIG_RECORDER). Observations are in the API's terms, read through the rig
  backend as api.eef() and api.gripper() report them; images are stored upright, as the cameras deliver
  them (the file says "opencv"); there are no states (nothing to replay: a real robot). Its actions are
  the followers' commands, per arm six joint positions (rad) and a jaw *width* (m), not a -1..+1 command.
A file's own macros_image_convention ("opengl" or "opencv") decides its images wherever it is given.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

IMAGE_CONVENTIONS = {"opengl": True, "opencv": False}  # convention -> stored bottom row first
DEFAULT_IMAGES = {"encore": "opengl", "robomimic": "opencv", "encore-rig": "opencv"}  # where a producer does not say
RIG_RECORDER = "encore-rig"  # problem_info's `recorder` in the rig recorder's files
JAW_WIDTH_COMMANDS = {"encore-rig"}  # producers whose actions command the jaw by its width (m), not by sign


@dataclass(frozen=True)
class Producer:
    name: str  # "encore", "encore-rig", "robomimic", "libero", "robosuite-tools"
    image_convention: str | None  # None: the file does not say and its producer has no known default
    controller: dict | None  # the arm controller the file declares (controller_configs), if any

    @property
    def jaw_widths(self) -> bool:
        """Whether the actions' jaw components are widths in metres (else -1 open .. +1 close)."""
        return self.name in JAW_WIDTH_COMMANDS


def identify(data, env_args: dict, problem: dict, libero: bool) -> Producer:
    env_info = _json(data.attrs.get("env_info"))
    kwargs = env_args.get("env_kwargs") if isinstance(env_args.get("env_kwargs"), dict) else {}
    controller = kwargs.get("controller_configs") or env_info.get("controller_configs")
    if problem.get("recorder") == RIG_RECORDER:
        name = RIG_RECORDER
    elif "backend" in problem:
        name = "encore"
    elif libero:
        name = "libero"
    elif env_args:
        name = "robomimic"
    else:
        name = "robosuite-tools"
    stated = data.attrs.get("macros_image_convention")
    convention = _text(stated) if stated is not None else DEFAULT_IMAGES.get(name)
    return Producer(name, convention, controller if isinstance(controller, dict) else None)


def _json(raw) -> dict:
    if raw is None:
        return {}
    try:
        value = json.loads(_text(raw))
    except json.JSONDecodeError:
        return {}
    return value if isinstance(value, dict) else {}


def _text(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)
