# cell: rig.cup-inversion.stock.k0
"""Turn the cup upside down on the bimanual WidowX AI rig: find it in the overhead camera, grasp its body
with robot1 (the cup stands in front of robot1), lift it, roll the wrist half a turn and set it down.

Perception: sam3 (the rig's model server) or, where there is none, the cup's colour; the overhead view sees
its rim, whose points give the cup's axis and height.
"""

import math

import numpy as np

PROVENANCE = {
    "CAMERA": "chosen: cam_high looks down on the whole table",
    "PITCH_RAD": "measured: 45-75 degrees of pitch reach the table from 0.25 to 0.4 m in front of a base",
    "GRASP_BELOW_RIM_M": "chosen: halfway down a 9 cm cup",
    "OPEN_M": "measured: the jaw opens to 0.088 m; 8 cm clears a 7 cm cup",
    "ROLL_STEPS_RAD": "measured: in front of robot1's base the wrist rolls to 2.98 rad in steps; joint 5 stops at pi",
}

CAMERA = "cam_high"
PITCH_RAD = math.radians(45)
GRASP_BELOW_RIM_M = 0.045
OPEN_M = 0.08
LIFT_M = 0.12
ROLL_STEPS_RAD = (0.75, 1.5, 2.25, 2.98)


def rotation(pitch, roll):
    """The tool pitched down from pointing forward, then rolled about its own z axis."""
    c, s = math.cos(pitch), math.sin(pitch)
    forward = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    about_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    cr, sr = math.cos(roll), math.sin(roll)
    about_z = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return (about_y @ forward @ about_z).tolist()


def cup_rim(api):
    frame = api.capture(CAMERA)
    try:
        found = api.sam3("cup", cam=CAMERA)
        rows, cols = np.nonzero(found[0]["mask"]) if found else (np.array([]), np.array([]))
    except Exception as exc:
        api.log("sam3 unavailable, using colour:", str(exc)[:80])
        rgb = frame["rgb"].astype(int)
        rows, cols = np.nonzero((rgb[..., 2] > 120) & (rgb[..., 2] - np.maximum(rgb[..., 0], rgb[..., 1]) > 60))
    if rows.size == 0:
        raise RuntimeError("no cup in view")
    points = np.array([api.deproject(float(c), float(r), cam=CAMERA) for r, c in zip(rows[::7], cols[::7])])
    return points.mean(axis=0)


def run(api):
    rim = cup_rim(api)
    api.log("cup rim at", [round(float(v), 3) for v in rim])
    upright = rotation(PITCH_RAD, 0.0)
    grasp = [rim[0] - 0.02, rim[1], rim[2] - GRASP_BELOW_RIM_M]
    api.grip(OPEN_M, arm="robot1")
    api.move([grasp[0] - 0.06, grasp[1], grasp[2] + 0.04], upright, arm="robot1")
    api.move(grasp, upright, arm="robot1")
    api.log("robot1 jaw closed at", round(api.grip(0.0, arm="robot1"), 4))
    api.move([grasp[0], grasp[1], grasp[2] + LIFT_M], upright, arm="robot1")
    for roll in ROLL_STEPS_RAD:  # the wrist rolls in steps: each a short straight motion the driver can check
        over = rotation(PITCH_RAD, roll)
        api.move([grasp[0], grasp[1], grasp[2] + LIFT_M], over, arm="robot1")
    api.move([grasp[0], grasp[1], grasp[2] + 0.01], over, arm="robot1")
    api.grip(OPEN_M, arm="robot1")
    api.move([grasp[0] - 0.08, grasp[1], grasp[2] + 0.06], over, arm="robot1")
