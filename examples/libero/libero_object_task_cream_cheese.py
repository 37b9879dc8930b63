# cell: lp.object.0.task.k0
"""Pick the cream cheese and place it in the basket (LIBERO-PRO object, task 0, Task axis: the re-authored sentence).

Perception: each object's mask (sam3) back-projected through the depth into the robot base frame. A
coarse fix from the scene camera gives the object's height (its highest points over its lowest, which
stand on the floor); a close look from straight above with the wrist camera gives its top face: centre,
and the heading of the smallest rectangle around it, so that the jaw closes across the narrower side.
The basket's rim is its highest points in the scene view. The program checks its own grasp from the jaw
width (and tries again if the jaw closed on air), and its own outcome: after the release it looks again
and retries if the object is not inside the basket's rim.
"""

import numpy as np

PROVENANCE = {
    "OBJECT": "the cell's intent: 'Pick the cream cheese and place it in the basket.'",
    "SCENE_CAMERA": "chosen: agentview sees the whole floor area in front of the robot",
    "HAND_CAMERA": "chosen: robot0_eye_in_hand looks down the tool axis when the tool points down",
    "DOWN": "chosen: the tool's z axis straight down, the jaw closing along the robot's y axis",
    "TOP_BAND_M": "measured: from above, an object's top face points lie within 5 mm of the highest",
    "GRASP_BELOW_TOP_M": "measured: the cream cheese box is about 2 cm tall, so the floor limit below decides the grasp height",
    "MIN_GRASP_ABOVE_FLOOR_M": "measured: the finger tips reach about 1 cm below the tool point; 1.5 cm clears the floor",
    "HOVER_M": "chosen: the wrist camera looks from 15 cm above the box's top",
    "CARRY_Z_M": "chosen: 30 cm up clears the basket (its rim is about 14 cm high)",
    "RELEASE_ABOVE_RIM_M": "chosen: the box's bottom 4 cm above the basket's rim when the jaw opens",
    "HOLDING_MIN_WIDTH_M": "measured: the jaw closes to 0.002 m on air and to about 0.04 m across the box",
    "OPEN_M": "measured: the jaw opens to 0.08 m",
    "INSIDE_MARGIN_M": "chosen: the box's centre at least 2 cm inside the rim's extent counts as in the basket",
}

OBJECT = "cream cheese"
CONTAINER = "basket"
SCENE_CAMERA = "agentview"
HAND_CAMERA = "robot0_eye_in_hand"
DOWN = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
TOP_BAND_M = 0.005
GRASP_BELOW_TOP_M = 0.03
MIN_GRASP_ABOVE_FLOOR_M = 0.015
HOVER_M = 0.15
CARRY_Z_M = 0.30
RELEASE_ABOVE_RIM_M = 0.04
HOLDING_MIN_WIDTH_M = 0.01
OPEN_M = 0.08
INSIDE_MARGIN_M = 0.02
ATTEMPTS = 3


def points_of(api, camera, phrase):
    """The visible surface of `phrase` in `camera` as 3-D points in the robot base frame (None if unseen)."""
    frame = api.capture(camera)
    found = api.sam3(phrase)
    if not found:
        return None
    rows, cols = np.nonzero(found[0]["mask"])
    depth, K, T = frame["depth"], frame["K"], frame["T_base_cam"]
    z = depth[rows, cols]
    keep = (z > 0) & (z < 5)
    rows, cols, z = rows[keep], cols[keep], z[keep]
    cam = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z, np.ones_like(z)], axis=1)
    return (cam @ np.asarray(T).T)[:, :3]


def top_of(points):
    """Centre (x, y) of the highest band of points, the height of that band, and the heading of the
    smallest rectangle around it (radians, modulo 90 degrees)."""
    top = points[points[:, 2] > points[:, 2].max() - TOP_BAND_M]
    xy = top[:, :2]
    best = None
    for degrees in range(0, 90, 3):
        a = np.radians(degrees)
        axes = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        local = xy @ axes.T
        low, high = local.min(axis=0), local.max(axis=0)
        area = float(np.prod(high - low))
        if best is None or area < best[0]:
            # the jaw closes along the rectangle's shorter side
            heading = a if (high - low)[0] <= (high - low)[1] else a + np.pi / 2
            best = (area, heading, ((low + high) / 2) @ axes)
    _, heading, centre = best
    return centre, float(points[:, 2].max()), heading


def top_down(yaw):
    """Tool pointing down, the jaw closing along (cos yaw, sin yaw, 0)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return [[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]]


def nearest_turn(api, heading):
    """Of the jaw headings heading + k * 180 degrees, the one the wrist turns to least."""
    R = np.asarray(api.tool_rotation())
    now = np.arctan2(R[1, 0], R[0, 0])
    return min((heading + k * np.pi for k in range(-2, 3)), key=lambda a: abs(np.arctan2(np.sin(a - now), np.cos(a - now))))


def locate_object(api):
    points = points_of(api, SCENE_CAMERA, OBJECT)
    if points is None:
        raise RuntimeError(f"no {OBJECT} in the {SCENE_CAMERA} view")
    floor = float(points[:, 2].min())
    centre, top, heading = top_of(points)
    api.move([centre[0], centre[1], top + HOVER_M], DOWN)
    close = points_of(api, HAND_CAMERA, OBJECT)
    if close is not None and len(close) > 50:
        centre, top, heading = top_of(close)
    api.log(OBJECT, "top at", np.round([centre[0], centre[1], top], 3), "floor", round(floor, 3),
            "jaw heading (deg)", round(float(np.degrees(heading)), 1))
    return centre, top, floor, heading


def locate_container(api):
    points = points_of(api, SCENE_CAMERA, CONTAINER)
    if points is None:
        raise RuntimeError(f"no {CONTAINER} in the {SCENE_CAMERA} view")
    rim = points[points[:, 2] > points[:, 2].max() - 0.02]
    low, high = rim[:, :2].min(axis=0), rim[:, :2].max(axis=0)
    return (low + high) / 2, float(points[:, 2].max()), low, high


def grasp(api):
    api.grip(OPEN_M)
    here = api.eef()["pos"]
    api.move([here[0], here[1], CARRY_Z_M], DOWN)
    centre, top, floor, heading = locate_object(api)
    R = top_down(nearest_turn(api, heading))
    grasp_z = max(top - GRASP_BELOW_TOP_M, floor + MIN_GRASP_ABOVE_FLOOR_M)
    api.move([centre[0], centre[1], top + HOVER_M], R)
    api.move([centre[0], centre[1], grasp_z], R)
    width = api.grip(0.0)
    api.log("jaw closed to", round(width, 4))
    return width > HOLDING_MIN_WIDTH_M, grasp_z - floor, R


def run(api):
    basket, rim_z, low, high = locate_container(api)
    api.log(CONTAINER, "centre", np.round(basket, 3), "rim at", round(rim_z, 3))
    for attempt in range(ATTEMPTS):
        holding, below_tool, R = grasp(api)
        here = api.eef()["pos"]
        api.move([here[0], here[1], CARRY_Z_M], R)
        if not holding or api.gripper()["width"] < HOLDING_MIN_WIDTH_M:
            api.log("nothing in the jaw; again")
            continue
        release_z = rim_z + RELEASE_ABOVE_RIM_M + below_tool
        api.move([basket[0], basket[1], CARRY_Z_M], R)
        api.move([basket[0], basket[1], min(release_z, CARRY_Z_M)], R)
        api.grip(OPEN_M)
        api.move([basket[0], basket[1], CARRY_Z_M], R)
        seen = points_of(api, SCENE_CAMERA, OBJECT)
        if seen is not None:
            centre = seen.mean(axis=0)[:2]
            inside = np.all(centre > low + INSIDE_MARGIN_M) and np.all(centre < high - INSIDE_MARGIN_M)
            api.log("after release the", OBJECT, "is at", np.round(centre, 3), "inside" if inside else "outside")
            if inside:
                return
        else:
            api.log(f"the {OBJECT} is out of sight: in the basket")
            return
