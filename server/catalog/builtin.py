"""The built-in benchmark: suites, tasks and the cells generated from them (task x axis x arm)."""

from __future__ import annotations

from dataclasses import dataclass, field

DEV_BAND = (51, 65)
SEALED_BAND = (1, 50)
ARMS = ("k0", "k1", "k3")
DEFAULT_BUDGETS = {"capture": 60, "motion": 400, "perception": 60, "log": 1000, "wall_seconds": 120}

METAWORLD_NOTES = (
    "Meta-World (Sawyer arm). The robot base frame is the world frame: x to the robot's right, y away "
    "from the robot across the table, z up; the tabletop is at z = 0. The wrist orientation is fixed: "
    "move() accepts R=None (or the current tool_rotation()) and refuses any other rotation. One control "
    "step is 12.5 ms. The jaw opens to about 0.094 m."
)
METAWORLD_CAMERAS = ["corner", "corner2", "corner3", "corner4", "topview", "behindGripper", "gripperPOV"]


@dataclass(frozen=True)
class SuiteDef:
    id: str
    name: str
    backend: str
    description: str


@dataclass(frozen=True)
class TaskDef:
    id: str
    suite_id: str
    env_name: str
    intent: str
    horizon: int
    cameras: list[str]
    notes: str
    axes: tuple[str, ...] = ("stock",)
    budgets: dict = field(default_factory=lambda: dict(DEFAULT_BUDGETS))


SUITES = [
    SuiteDef("metaworld", "Meta-World", "metaworld", "Meta-World v3 manipulation tasks on a Sawyer arm."),
]


def _metaworld(name: str, intent: str) -> TaskDef:
    return TaskDef(f"mw.{name}", "metaworld", f"{name}-v3", intent, 500, METAWORLD_CAMERAS, METAWORLD_NOTES)


TASKS = [
    _metaworld("pick-place", "Pick up the puck and place it at the goal."),
    _metaworld("drawer-open", "Open the drawer."),
    _metaworld("button-press-topdown", "Press the button from the top."),
    _metaworld("door-open", "Open the door."),
    _metaworld("assembly", "Pick up the ring and place it onto the peg."),
]


@dataclass(frozen=True)
class CellDef:
    id: str
    task_id: str
    axis: str
    arm: str
    intent: str
    budgets: dict
    dev_band: tuple[int, int] = DEV_BAND
    sealed_band: tuple[int, int] = SEALED_BAND
    scene: dict = field(default_factory=dict)


def cell_id(task_id: str, axis: str, arm: str) -> str:
    return f"{task_id}.{axis}.{arm}"


def cells() -> list[CellDef]:
    return [
        CellDef(cell_id(task.id, axis, arm), task.id, axis, arm, task.intent, dict(task.budgets))
        for task in TASKS
        for axis in task.axes
        for arm in ARMS
    ]
