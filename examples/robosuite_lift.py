# cell: rs.lift.stock.k0
"""Lift the red cube: find it in RGB-D, look again from above with the wrist camera, grasp it across
two faces, lift.

Perception: the cube's mask (sam3) back-projected through the depth into the robot base frame; the
points of its top face give its centre and, from the smallest rectangle around them, its heading.
The program checks its own grasp from the jaw width and tries again if the jaw closed on air.
"""

import math

import numpy as np

PROVENANCE = {
    "SCENE_CAMERA": "chosen: agentview sees the whole table from the front",
    "HAND_CAMERA": "chosen: robot0_eye_in_hand looks down the tool axis, at the cube's whole top face from above",
    "TOP_BAND_M": "measured: from above, the top face's points lie within 1 mm of the highest; 5 mm is safe",
    "GRASP_BELOW_TOP_M": "measured: the cube's top settles 4 cm above the table; the tool point goes halfway down",
    "HOVER_M": "chosen: the hand looks from 12 cm above the cube's top, clear of it",
    "HOLDING_MIN_WIDTH_M": "measured: the jaw closes to 0.002 m on air, 0.039-0.043 m across the cube (seeds 51-65)",
    "LIFT_M": "chosen: the cube counts as lifted 4 cm above the table; 15 cm is well clear",
    "OPEN_M": "measured: the jaw opens to 0.08 m",
}

SCENE_CAMERA = "agentview"
HAND_CAMERA = "robot0_eye_in_hand"
TOP_BAND_M = 0.005
GRASP_BELOW_TOP_M = 0.02
HOVER_M = 0.12
HOLDING_MIN_WIDTH_M = 0.03
LIFT_M = 0.15
OPEN_M = 0.08
ATTEMPTS = 3


def cube_points(api, camera):
    """The cube's visible surface as 3-D points in the robot base frame."""
    frame = api.capture(camera)
    found = api.sam3("cube")
    if not found:
        raise RuntimeError(f"no cube in the {camera} view")
    rows, cols = np.nonzero(found[0]["mask"])
    depth, K, T = frame["depth"], frame["K"], frame["T_base_cam"]
    z = depth[rows, cols]
    cam = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z, np.ones_like(z)], axis=1)
    return (cam @ T.T)[:, :3]


def top_face(points):
    """Centre (x, y), top height and heading (radians, modulo 90 degrees) of the cube's top face: the
    smallest rectangle around the top points, over headings 0..89 degrees."""
    top = points[points[:, 2] > points[:, 2].max() - TOP_BAND_M]
    xy = top[:, :2]
    best = None
    for degrees in range(90):
        a = math.radians(degrees)
        axes = np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
        local = xy @ axes.T
        low, high = local.min(axis=0), local.max(axis=0)
        area = float(np.prod(high - low))
        if best is None or area < best[0]:
            best = (area, a, ((low + high) / 2) @ axes)
    _, heading, centre = best
    return centre, float(top[:, 2].max()), heading


def top_down(yaw):
    """Tool pointing down, the jaw closing along (cos yaw, sin yaw, 0)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return [[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]]


def jaw_heading(api, face_heading):
    """Of the cube's two face normals (each also reversed), the one the wrist turns to least."""
    R = np.asarray(api.tool_rotation())
    now = math.atan2(R[1, 0], R[0, 0])
    options = [face_heading + k * math.pi / 2 for k in range(-4, 5)]
    return min(options, key=lambda a: abs(math.atan2(math.sin(a - now), math.cos(a - now))))


def locate(api):
    """A coarse fix from the scene camera, then a close look from above with the hand camera."""
    points = cube_points(api, SCENE_CAMERA)
    centre, top, _ = top_face(points)
    api.move([centre[0], centre[1], top + HOVER_M])
    centre, top, heading = top_face(cube_points(api, HAND_CAMERA))
    api.log("cube top at", np.round([centre[0], centre[1], top], 3), "heading (deg)", round(math.degrees(heading), 1))
    return centre, top, heading


def grasp(api):
    api.grip(OPEN_M)
    centre, top, heading = locate(api)
    R = top_down(jaw_heading(api, heading))
    api.move([centre[0], centre[1], top + HOVER_M], R)
    api.move([centre[0], centre[1], top - GRASP_BELOW_TOP_M], R)
    width = api.grip(0.0)
    api.log("jaw closed to", round(width, 4))
    return width > HOLDING_MIN_WIDTH_M, centre, top, R


def run(api):
    for attempt in range(ATTEMPTS):
        holding, centre, top, R = grasp(api)
        if holding:
            api.move([centre[0], centre[1], top + LIFT_M], R)
            if api.gripper()["width"] > HOLDING_MIN_WIDTH_M:  # still in the jaw at the top
                return
            api.log("the cube slipped out")
        else:
            api.log("closed on air")
        api.grip(OPEN_M)
        api.move([centre[0], centre[1], top + HOVER_M], R)
