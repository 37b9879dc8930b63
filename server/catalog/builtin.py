"""The built-in benchmark: suites, tasks, and the cells generated from them (task x axis x arm).

Axes in the manner of LIBERO-PRO: `stock`; `pos`, the task's objects relocated outside the range its
demonstrations come from; `task`, a re-authored sentence with another rewarded end state in the same
scene. Neither perturbed axis has demonstrations of its own: its cells get the stock task's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

DEV_BAND = (51, 65)
SEALED_BAND = (1, 50)
# arm -> (demonstrations per source task, pack variant); the images-only, raw and no-verification arms
# are the paper's ablations and come on the stock axis only. k3-noverify is k3 with the verification
# loop removed: its cells get no development episodes, so the agent freezes a program it never ran.
ARMS = {"k0": (0, None), "k1": (1, "full"), "k3": (3, "full"), "k3-images": (3, "images"), "k3-raw": (3, "raw"),
        "k3-noverify": (3, "full")}
ABLATION_ARMS = ("k3-images", "k3-raw", "k3-noverify")
# A cell's development budget as it is created (an admin may change it: PATCH /cells/{cell}/development).
DEV_EPISODES, DEV_VERSIONS = 100, 20
ARM_DEV_EPISODES = {"k3-noverify": 0}
DEFAULT_BUDGETS = {"capture": 60, "motion": 400, "perception": 60, "log": 1000, "wall_seconds": 120}

ORACLE_NOTE = (
    "In simulation sam3() and ground() are oracles: they read the renderer's segmentation and match the "
    "prompt against the scene's object names: {names}. vqa() needs a vision model on the worker and "
    "otherwise raises ApiError('vqa is unavailable ...')."
)
METAWORLD_NOTES = (
    "Meta-World (Sawyer arm). The robot base frame is the world frame: x to the robot's right, y away "
    "from the robot across the table, z up; the tabletop is at z = 0. The wrist orientation is fixed: "
    "move() accepts R=None (or the current tool_rotation()) and refuses any other rotation. One control "
    "step is 12.5 ms."
)
METAWORLD_CAMERAS = ["corner", "corner2", "corner3", "corner4", "topview", "behindGripper", "gripperPOV"]
ROBOSUITE_NOTES = (
    "robosuite (Franka Panda, operational-space control). Every pose is in the frame of robot0's base: "
    "x forward from the robot, y to its left, z up. The tool frame sits between the finger pads; its z "
    "axis points out of the hand and the jaw closes along its x axis. move() takes a target position and, "
    "optionally, a 3x3 tool rotation R. One control step is 50 ms. Arms: {arms}."
)
ROBOSUITE_CAMERAS = ["frontview", "birdview", "agentview", "sideview", "robot0_robotview", "robot0_eye_in_hand"]


@dataclass(frozen=True)
class SuiteDef:
    id: str
    name: str
    backend: str
    description: str


@dataclass(frozen=True)
class Axis:
    intent: str | None = None  # the re-authored sentence (task axis)
    env_name: str | None = None  # the rewarded task, if not the task's own
    scene: dict = field(default_factory=dict)  # backend overrides (pos axis)


STOCK, POS = Axis(), Axis(scene={"layout": "pos"})


@dataclass(frozen=True)
class TaskDef:
    id: str
    suite_id: str
    env_name: str
    intent: str
    horizon: int
    cameras: list[str]
    notes: str
    objects: dict[str, list[str]]
    axes: dict[str, Axis] = field(default_factory=lambda: {"stock": STOCK, "pos": POS})
    budgets: dict = field(default_factory=lambda: dict(DEFAULT_BUDGETS))
    judge: str = "predicate"  # or "human": a person judges each sealed trial (the rig)
    sealed_band: tuple[int, int] = SEALED_BAND
    arms: tuple[str, ...] | None = None  # the arms it has cells for (None: every arm)
    scripted_demos: bool = True  # False: its demonstrations are recorded by people (teleoperation) and uploaded


SUITES = [
    SuiteDef("metaworld", "Meta-World", "metaworld", "Meta-World v3 manipulation tasks on a Sawyer arm."),
    SuiteDef("robosuite", "robosuite", "robosuite", "robosuite 1.5 manipulation tasks on Franka Panda arms."),
]


def _metaworld(name: str, intent: str, objects: dict, task_axis: Axis | None = None) -> TaskDef:
    axes = {"stock": STOCK, "pos": POS} | ({"task": task_axis} if task_axis else {})
    return TaskDef(f"mw.{name}", "metaworld", f"{name}-v3", intent, 500, METAWORLD_CAMERAS, METAWORLD_NOTES,
                   objects, axes)


TASKS = [
    _metaworld("pick-place", "Pick up the puck and place it at the goal.",
               {"puck": ["geom:objGeom"], "goal": ["site:goal"]}),
    _metaworld("drawer-open", "Open the drawer.",
               {"drawer handle": ["geom:objGeom"], "drawer": ["body:drawer_link"], "cabinet": ["body:drawercase_link"]},
               Axis("Close the drawer.", "drawer-close-v3")),
    _metaworld("drawer-close", "Close the drawer.",
               {"drawer handle": ["geom:objGeom"], "drawer": ["body:drawer_link"], "cabinet": ["body:drawercase_link"]},
               Axis("Open the drawer.", "drawer-open-v3")),
    _metaworld("door-open", "Open the door.",
               {"door": ["body:door_link"], "door handle": ["geom:handle"], "cabinet": ["body:doorlockB"],
                "goal": ["site:goal"]},
               Axis("Close the door.", "door-close-v3")),
    _metaworld("button-press-topdown", "Press the button from the top.",
               {"button": ["body:button", "geom:btnGeom"], "button box": ["body:buttonbox"]}),
    _metaworld("assembly", "Pick up the ring and place it onto the peg.",
               {"ring": ["body:asmbly_peg"], "ring handle": ["geom:WrenchHandle"], "peg": ["body:peg"]}),
    _metaworld("peg-insert-side", "Insert the peg into the hole from the side.",
               {"peg": ["body:peg", "geom:peg"], "hole": ["site:hole"]}),
]


def _robosuite(name: str, env_name: str, intent: str, horizon: int, objects: dict,
               cameras: list[str] = ROBOSUITE_CAMERAS, arms: str = "one ('right', or 0)") -> TaskDef:
    return TaskDef(f"rs.{name}", "robosuite", env_name, intent, horizon, cameras, ROBOSUITE_NOTES.format(arms=arms),
                   objects)


TASKS += [
    _robosuite("lift", "Lift", "Lift the red cube.", 200, {"cube": ["body:cube_main"], "table": ["body:table"]}),
    _robosuite("stack", "Stack", "Stack the red cube on top of the green cube.", 300,
               {"red cube": ["body:cubeA_main"], "green cube": ["body:cubeB_main"], "table": ["body:table"]}),
    _robosuite("pick-place-can", "PickPlaceCan", "Put the can into the bin where it belongs.", 400,
               {"can": ["body:Can_main"], "source bin": ["body:bin1"], "target bin": ["body:bin2"]},
               cameras=[c for c in ROBOSUITE_CAMERAS if c != "sideview"]),
    _robosuite("nut-assembly-round", "NutAssemblyRound", "Fit the round nut onto the round peg.", 400,
               {"round nut": ["body:RoundNut_main"], "nut handle": ["geom:RoundNut_g8_visual"], "round peg": ["body:peg2"],
                "square peg": ["body:peg1"]}),
    _robosuite("door", "Door", "Open the door.", 400,
               {"door": ["body:Door_door"], "door handle": ["geom:Door_handle_visual"], "door frame": ["body:Door_frame"]}),
    _robosuite("two-arm-handover", "TwoArmHandover", "Hand the hammer over from one arm to the other.", 400,
               {"hammer": ["body:hammer_root"], "hammer handle": ["geom:hammer_handle_vis"],
                "hammer head": ["geom:hammer_head_vis"]},
               cameras=ROBOSUITE_CAMERAS + ["robot1_robotview", "robot1_eye_in_hand"],
               arms="two, 'robot0' (or 0) and 'robot1' (or 1), side by side"),
]

# LIBERO-PRO, the paper's own benchmark: 3 suites x 10 tasks x (stock, pos, task), run by LIBERO workers.
from server.catalog import libero_catalog  # noqa: E402

SUITES += libero_catalog.suite_defs(SuiteDef)
TASKS += libero_catalog.tasks(TaskDef, Axis)

# The bimanual WidowX AI rig, judged by a person (server/catalog/rig_catalog.py).
from server.catalog import rig_catalog  # noqa: E402

SUITES += rig_catalog.suite_defs(SuiteDef)
TASKS += rig_catalog.tasks(TaskDef, Axis)


@dataclass(frozen=True)
class CellDef:
    id: str
    task_id: str
    axis: str
    arm: str
    intent: str
    budgets: dict
    env_name: str | None
    scene: dict
    demo_tasks: list[str]
    dev_episodes: int = DEV_EPISODES
    dev_versions: int = DEV_VERSIONS
    dev_band: tuple[int, int] = DEV_BAND
    sealed_band: tuple[int, int] = SEALED_BAND


def task_by_id(task_id: str) -> TaskDef:
    for task in TASKS:
        if task.id == task_id:
            return task
    raise ValueError(f"unknown task {task_id!r}; built-in tasks: {', '.join(t.id for t in TASKS)}")


def backend_of(task: TaskDef) -> str:
    return next(s.backend for s in SUITES if s.id == task.suite_id)


def cell_id(task_id: str, axis: str, arm: str) -> str:
    return f"{task_id}.{axis}.{arm}"


def cells() -> list[CellDef]:
    return [
        CellDef(cell_id(task.id, name, arm), task.id, name, arm, axis.intent or task.intent, dict(task.budgets),
                axis.env_name, dict(axis.scene), [] if arm == "k0" else [task.id],
                dev_episodes=ARM_DEV_EPISODES.get(arm, DEV_EPISODES), sealed_band=task.sealed_band)
        for task in TASKS
        for name, axis in task.axes.items()
        for arm in (task.arms or ARMS)
        if name == "stock" or arm not in ABLATION_ARMS
    ]


def task_notes(task: TaskDef) -> str:
    if task.judge == "human":  # the rig: no renderer, so no oracle (its notes say how perception is served)
        return task.notes
    return f"{task.notes}\n{ORACLE_NOTE.format(names=', '.join(repr(n) for n in task.objects))}"
