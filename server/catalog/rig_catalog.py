"""The bimanual WidowX AI rig in the catalog: the paper's two real-robot tasks, cube handover and cup
inversion, run by the `rig` backend (worker/backends/rig.py) on a worker that has a rig configured.

Pure data, as libero_catalog is. A rig task is judged by a person, not a predicate (`judge="human"`): its
sealed band is a short series of trials (ENCORE_RIG_TRIALS, default 10, the paper's), run one by one by an
operator who arranges each initial state; a judge key marks each trial (server/trials/). Development
runs go straight to the rig (or to the simulated rig, where the worker's ENCORE_RIG_CONFIG points at
one); nobody judges them. Arms: k0, and k1/k3 with packs of demonstrations recorded on the rig
(uploaded like any other, in the robomimic/LIBERO layout).
"""

from __future__ import annotations

import os

SUITE = ("rig", "WidowX AI rig", "rig",
         "The bimanual Trossen WidowX AI rig: two 6-DoF arms with parallel jaws and four RealSense D405 cameras. "
         "Episodes are judged by a person.")
TRIALS = int(os.environ.get("ENCORE_RIG_TRIALS", "10"))
DEV_BAND = (51, 65)
HORIZON = 2400  # ticks of 50 ms spent moving: 120 s of motion
CAMERAS = ["cam_high", "cam_front", "cam_left", "cam_right"]
ARMS = ("k0", "k3")
BUDGETS = {"capture": 60, "motion": 400, "perception": 60, "log": 1000, "wall_seconds": 180}
NOTES = (
    "The bimanual Trossen WidowX AI rig (real hardware; trossen_arm driver). Arms: 'robot0' (or 0) and "
    "'robot1' (or 1). Every pose is in the frame of robot0's base: x forward from robot0, y to its left, z "
    "up; robot1's base stands where the rig's calibration puts it (the simulated rig: 0.6 m to robot0's "
    "right, -y, facing the same way). The tool frame is between the jaw's fingers: its z axis points out "
    "of the hand and the jaw closes along its x axis; the wrist cannot point the tool straight down over "
    "most of the table (pitch it 45-75 degrees down from forward). move() takes a target and optionally a "
    "3x3 tool rotation R; a target outside the rig's workspace, or one the arm cannot reach on a straight "
    "line, is refused (ApiError) before anything moves. Motions are timed for at most 0.25 m/s. The jaw "
    "opens to 0.088 m. Cameras: {cameras}, RGB-D with depth aligned to colour, intrinsics from the device "
    "and extrinsics from the rig's calibration. sam3() and ground() are served by a model server (there is "
    "no renderer to read here) and raise ApiError where none is configured; vqa() needs a vision model. A "
    "controller fault ends the episode (arm_fault). There is no success flag: a person judges each trial."
)


def suite_defs(SuiteDef) -> list:
    return [SuiteDef(*SUITE)]


def tasks(TaskDef, Axis) -> list:
    notes = NOTES.format(cameras=", ".join(CAMERAS))
    common = dict(horizon=HORIZON, cameras=list(CAMERAS), notes=notes, objects={}, axes={"stock": Axis()},
                  budgets=dict(BUDGETS), judge="human", sealed_band=(1, TRIALS), arms=ARMS, scripted_demos=False)
    return [
        TaskDef("rig.cube-handover", "rig", "cube_handover",
                "Pick up the cube with one arm, hand it over to the other arm, and hold it up with the other arm.",
                **common),
        TaskDef("rig.cup-inversion", "rig", "cup_inversion",
                "Turn the cup upside down and set it back on the table.", **common),
    ]
