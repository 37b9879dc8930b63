# cell: rig.cube-handover.stock.k0
"""Hand the cube over on the bimanual WidowX AI rig: find it in the overhead camera, pick it up with robot0,
meet robot1 between the arms, close robot1's jaw on it, open robot0's, and lift it with robot1.

Perception: the cube's mask from sam3 (the rig's model server) or, where there is none, its colour; its
pixels back-projected through the aligned depth into robot0's base frame. The wrist cannot point straight
down, so both arms grasp with the tool pitched 60 degrees down from pointing forward.
"""

import math

import numpy as np

PROVENANCE = {
    "CAMERA": "chosen: cam_high looks down on the whole table",
    "PITCH_RAD": "measured: 45-75 degrees of pitch reach the table from 0.25 to 0.4 m in front of a base",
    "HOVER_M": "chosen: 8 cm above the cube's top, clear of it",
    "HANDOVER": "chosen: between the arms (robot1's base is 0.6 m to the right), 20 cm up",
    "OPEN_M": "measured: the jaw opens to 0.088 m; 6 cm clears a 4 cm cube",
}

CAMERA = "cam_high"
PITCH_RAD = math.radians(60)
HOVER_M = 0.08
HANDOVER = (0.30, -0.30, 0.20)
OPEN_M = 0.06
CLEARANCE_M = 0.05


def pitched():
    """The tool pitched down by PITCH_RAD from pointing forward (+x), the jaw closing along y."""
    c, s = math.cos(PITCH_RAD), math.sin(PITCH_RAD)
    forward = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    about_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return (about_y @ forward).tolist()


def cube_pixels(api, frame):
    try:
        found = api.sam3("red cube", cam=CAMERA)
        if found:
            return np.nonzero(found[0]["mask"])
    except Exception as exc:  # no model server: the cube is the reddest thing on the table
        api.log("sam3 unavailable, using colour:", str(exc)[:80])
    rgb = frame["rgb"].astype(int)
    red = (rgb[..., 0] > 120) & (rgb[..., 0] - np.maximum(rgb[..., 1], rgb[..., 2]) > 60)
    return np.nonzero(red)


def cube_top(api):
    frame = api.capture(CAMERA)
    rows, cols = cube_pixels(api, frame)
    if rows.size == 0:
        raise RuntimeError("no cube in view")
    points = np.array([api.deproject(float(c), float(r), cam=CAMERA) for r, c in zip(rows[::7], cols[::7])])
    top = points[points[:, 2] > points[:, 2].max() - 0.005]
    return top.mean(axis=0)


def run(api):
    R = pitched()
    cube = cube_top(api)
    api.log("cube top at", [round(float(v), 3) for v in cube])
    api.grip(OPEN_M, arm="robot0")
    api.move([cube[0], cube[1], cube[2] + HOVER_M], R, arm="robot0")
    api.move([cube[0], cube[1], max(cube[2] - 0.01, 0.02)], R, arm="robot0")
    held = api.grip(0.0, arm="robot0")
    api.log("robot0 jaw closed at", round(held, 4))
    api.move([cube[0], cube[1], cube[2] + CLEARANCE_M + HOVER_M], R, arm="robot0")
    api.move(list(HANDOVER), R, arm="robot0")
    api.grip(OPEN_M, arm="robot1")
    api.move([HANDOVER[0], HANDOVER[1] - 0.06, HANDOVER[2]], R, arm="robot1")
    api.grip(0.0, arm="robot1")
    api.grip(OPEN_M, arm="robot0")
    api.move([HANDOVER[0] - 0.05, 0.0, HANDOVER[2] + 0.05], R, arm="robot0")
    api.move([HANDOVER[0], HANDOVER[1] - 0.06, HANDOVER[2] + 0.08], R, arm="robot1")
