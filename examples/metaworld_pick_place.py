# cell: mw.pick-place.stock.k0
"""Pick the red puck and hold it at the blue target, from RGB-D observations only.

Perception: back-project one RGB-D frame into a point cloud in the robot base frame, take the red
points near the table (the puck) and the blue points (the target marker). The program checks its own
grasp from the jaw width and retries once if it closed on air.
"""

import numpy as np

PROVENANCE = {
    "TABLE_BAND_M": "measured: red points of the puck lie below 5 cm above the table in development frames",
    "TABLE_MIN_Y_M": "measured: the tabletop's points lie beyond y = 0.4 m; nearer red is the robot's pedestal",
    "HOVER_M": "chosen: clears the puck by ~6 cm",
    "HOLDING_MIN_WIDTH_M": "measured: the jaw closes to ~0.024 m on air, ~0.04 m on the puck",
}

CAMERA = "corner"
TABLE_BAND_M = 0.05
TABLE_MIN_Y_M = 0.4
HOVER_M = 0.10
GRASP_Z_M = 0.025
CARRY_Z_M = 0.15
OPEN_M = 0.1
HOLDING_MIN_WIDTH_M = 0.03


def point_cloud(frame):
    """Every pixel's 3-D point in the robot base frame, with its colour."""
    depth = frame["depth"]
    K, T = frame["K"], frame["T_base_cam"]
    v, u = np.indices(depth.shape)
    x = (u - K[0, 2]) / K[0, 0] * depth
    y = (v - K[1, 2]) / K[1, 1] * depth
    cam = np.stack([x, y, depth, np.ones_like(depth)], axis=-1).reshape(-1, 4)
    base = cam @ T.T
    return base[:, :3], frame["rgb"].reshape(-1, 3).astype(int)


def colour_mask(rgb, channel):
    others = [c for c in range(3) if c != channel]
    strong = rgb[:, channel]
    return (strong > 50) & (rgb[:, others[0]] < 0.35 * strong) & (rgb[:, others[1]] < 0.35 * strong)


def locate(api):
    points, rgb = point_cloud(api.capture(CAMERA))
    on_table = (points[:, 1] > TABLE_MIN_Y_M) & (points[:, 2] > -0.005)
    red_low = colour_mask(rgb, 0) & on_table & (points[:, 2] < TABLE_BAND_M)
    blue = colour_mask(rgb, 2) & (points[:, 2] > 0.02)
    if red_low.sum() < 3 or blue.sum() < 3:
        raise RuntimeError(f"puck or target not seen: {red_low.sum()} red, {blue.sum()} blue points")
    puck = np.median(points[red_low], axis=0)
    target = np.median(points[blue], axis=0)
    api.log("puck", np.round(puck, 3), "target", np.round(target, 3))
    return puck, target


def grasp(api, puck):
    api.grip(OPEN_M)
    api.move([puck[0], puck[1], HOVER_M])
    api.move([puck[0], puck[1], GRASP_Z_M])
    width = api.grip(0.0)
    return width > HOLDING_MIN_WIDTH_M


def run(api):
    puck, target = locate(api)
    for attempt in range(2):
        if grasp(api, puck):
            break
        api.log("closed on air, width", api.gripper()["width"])
        api.move([puck[0], puck[1], HOVER_M])
        puck, target = locate(api)
    api.move([puck[0], puck[1], CARRY_Z_M])
    api.move([target[0], target[1], max(target[2], CARRY_Z_M)])
    api.move(list(target))
    for _ in range(5):
        api.move(list(target))
