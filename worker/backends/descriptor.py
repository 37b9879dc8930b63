"""What a backend declares about itself, once, in its own module (as `DESCRIPTOR`): the episode video,
the demonstrations and the distiller read these facts instead of keeping tables of their own.

Adding a backend is a module `worker/backends/<name>.py` that defines its Backend class and its
DESCRIPTOR, a demonstrator, and the catalog's entry (server/catalog/builtin.py) with its tasks.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Descriptor:
    name: str  # the suite's `backend`, and this module's name
    implementation: str  # "module:Class", the Backend subclass
    env_type: int  # robomimic's EnvType in demonstration files (1 robosuite; 100 and up are ours)
    control_period: float  # seconds per control step
    demo_cameras: tuple[str, ...]  # the views a recorded demonstration stores (and state replay draws)
    scene_camera: str  # the episode video's camera
    demonstrator: str | None = None  # "module:function" recording a demonstration of a task
    upright_turns: int = 0  # quarter turns (np.rot90) that stand the raw renders upright for people
    visual_geom_groups: tuple[int, ...] | None = None  # what a scene render draws (None: MuJoCo's default)
    action_components: tuple[str, ...] | None = None  # one arm's action columns; None: the backend's own
    gripper_component: int = -1  # which of an arm's action components commands its jaw
    jaw_open_m: float | None = None  # where the file's finger joints measure closure, not opening
    task_demo_cameras: dict[str, tuple[str, ...]] = field(default_factory=dict)  # by env_name, where a task has more
    packages: tuple[str, ...] = ()  # whose versions change results (recorded with each result)
    video_interval_s: float | None = None  # simulated seconds between episode-video frames (None: video's default)
    # What the brief tells of the arms (JSON, declared by each worker as it registers): "act", what act()'s
    # numbers mean (absolute or relative, frame, units); "move", when move() stops (motion.PROGRESS_RULE, for
    # the backends that use it); "workspace", where the hand can go, in the base
    # frame; "jaw_m", the jaw's [closed, open] width as gripper() reports it; "joints_rad", each arm
    # joint's [low, high]; "by_env", any of these that a task (by env_name) changes.
    limits: dict = field(default_factory=dict)
    oracle_perception: bool = True  # sam3/ground may read the renderer's segmentation (False: a model server only)
    needs_env: str | None = None  # a worker declares this backend only where this variable is set (a rig's config)
    judge: str = "predicate"  # "human": no predicate here, a person judges (an episode's success stays None)
    # act() takes per arm an absolute tool pose in robot0's base frame and a grip command (robosuite's
    # family), which a file's controller commands are converted to (worker/distill/actions.py); False: act()
    # takes the simulator's one action space, as files store it (Meta-World)
    act_poses: bool = False
    # the arm controller (robosuite's controller_configs form) whose commands our own demonstrator records
    demo_controller: dict | None = None
    # "module:function": env_name -> the task file a foreign demonstration file names for it (LIBERO's
    # BDDL file, where its files' env_name is a scene class's), which an upload is checked against
    task_file: str | None = None
    # False: nothing to replay a demonstration's states on (a real robot), so a file must carry its camera
    # frames and its arms' signals
    replays_states: bool = True
    # the most a pack's distilled act() row may move a tool from the row before (m; None: rows as recorded):
    # longer steps are split, so a program can pass the rows to act() one after another (act() itself
    # takes more per step: the rig's SafetyLimits.act_step_m)
    act_step_m: float | None = None

    def declared_here(self, environ) -> bool:
        """Whether a worker with this environment offers the backend (importable is not enough for a rig)."""
        return self.needs_env is None or bool(environ.get(self.needs_env))

    def task_file_of(self, env_name: str) -> str | None:
        return _load(self.task_file)(env_name) if self.task_file else None

    def backend_class(self):
        return _load(self.implementation)

    def demonstrate(self):
        if self.demonstrator is None:
            raise ValueError(f"the {self.name} backend has no demonstrator")
        return _load(self.demonstrator)

    def cameras_for_demos(self, env_name: str) -> list[str]:
        return list(self.task_demo_cameras.get(env_name, self.demo_cameras))

    def jaw_width(self, finger_qpos):
        """The jaw opening (metres) from a file's two finger joints, (T, 2) (or one joint, (T,) or (T, 1))."""
        if finger_qpos.ndim == 1 or finger_qpos.shape[1] == 1:
            return abs(finger_qpos.reshape(-1)) * 2
        closure = finger_qpos[:, 0] - finger_qpos[:, 1]
        return self.jaw_open_m - closure if self.jaw_open_m is not None else closure

    def limits_for(self, env_name: str) -> dict:
        return {key: value for key, value in self.limits.items() if key != "by_env"} | \
            self.limits.get("by_env", {}).get(env_name, {})

    def gripper_channels(self, action_dim: int, arms: list[str]) -> dict[str, int]:
        """Which action component commands each arm's jaw (arms' actions stand side by side)."""
        per_arm = action_dim // max(len(arms), 1)
        return {arm: i * per_arm + self.gripper_component % per_arm for i, arm in enumerate(arms)}


def _load(reference: str):
    module, _, name = reference.partition(":")
    return getattr(importlib.import_module(module), name)
