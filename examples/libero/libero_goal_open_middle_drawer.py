# cell: lp.goal.0.stock.k0
"""Open the middle drawer of the cabinet (LIBERO-PRO goal, task 0).

Perception: the cabinet's mask (sam3) back-projected through the depth into the robot base frame, from
the scene camera. The drawers' handles stand out of the cabinet's side that faces the robot's left (+y):
its points farthest along +y. The middle handle is the band of those points at the middle drawer's
height (its fraction of the cabinet's height, measured on development seeds). The hand approaches along
-y with the jaw closing vertically across the horizontal bar, pinches it and pulls it out along +y. The
program checks its own outcome: the handle's points must have moved out by most of the pull, or it
tries again.
"""

import numpy as np

PROVENANCE = {
    "SCENE_CAMERA": "chosen: agentview sees the cabinet's handle side",
    "FRONT_BAND_M": "measured: the handles' bars stand 2 cm out of the drawer fronts; a 1.5 cm band holds them",
    "MIDDLE_FRACTION": "measured: the middle handle's centre is at 0.48 of the cabinet's height (seeds 51-55)",
    "HANDLE_BAND_M": "measured: a handle bar is about 1.6 cm high; the drawers' handles are 7 cm apart",
    "APPROACH_M": "chosen: the hand lines up 10 cm out from the handle",
    "PULL_M": "measured: LIBERO's middle drawer opens 0.16 m; the pull asks for a little more",
    "OPENED_M": "measured: the task counts the drawer open past 0.14 m",
    "OPEN_M": "measured: the jaw opens to 0.08 m",
}

CABINET = "wooden cabinet"
SCENE_CAMERA = "agentview"
# tool z along -y (into the cabinet's handle side), the jaw closing along z (across the horizontal bar)
FACING = [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]
FRONT_BAND_M = 0.015
MIDDLE_FRACTION = 0.48
HANDLE_BAND_M = 0.025
APPROACH_M = 0.10
PULL_M = 0.17
OPENED_M = 0.14
OPEN_M = 0.08
ATTEMPTS = 2


def cabinet_points(api):
    frame = api.capture(SCENE_CAMERA)
    found = api.sam3(CABINET)
    if not found:
        raise RuntimeError("no cabinet in view")
    rows, cols = np.nonzero(found[0]["mask"])
    depth, K, T = frame["depth"], frame["K"], np.asarray(frame["T_base_cam"])
    z = depth[rows, cols]
    keep = (z > 0) & (z < 5)
    rows, cols, z = rows[keep], cols[keep], z[keep]
    cam = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z, np.ones_like(z)], axis=1)
    return (cam @ T.T)[:, :3]


def middle_handle(points):
    bottom, top = float(points[:, 2].min()), float(points[:, 2].max())
    height = bottom + MIDDLE_FRACTION * (top - bottom)
    front = points[points[:, 1] > points[:, 1].max() - FRONT_BAND_M]
    near = front[np.abs(front[:, 2] - height) < HANDLE_BAND_M]
    if len(near) < 5:
        near = front
    return np.array([np.median(near[:, 0]), float(near[:, 1].max()), float(np.median(near[:, 2]))])


def run(api):
    for attempt in range(ATTEMPTS):
        handle = middle_handle(cabinet_points(api))
        api.log("middle handle at", np.round(handle, 3))
        api.grip(OPEN_M)
        here = api.eef()["pos"]
        api.move([here[0], here[1], max(here[2], handle[2] + 0.1)], FACING)
        api.move([handle[0], handle[1] + APPROACH_M, handle[2]], FACING)
        api.move([handle[0], handle[1] - 0.005, handle[2]], FACING)
        width = api.grip(0.0)
        api.log("jaw closed to", round(width, 4))
        for fraction in (0.25, 0.5, 0.75, 1.0):
            api.move([handle[0], handle[1] + PULL_M * fraction, handle[2]], FACING)
        api.grip(OPEN_M)
        api.move([handle[0], handle[1] + PULL_M + 0.05, handle[2]], FACING)
        moved = middle_handle(cabinet_points(api))
        api.log("the handle is now at", np.round(moved, 3))
        if moved[1] - handle[1] > OPENED_M - 0.02:
            return
