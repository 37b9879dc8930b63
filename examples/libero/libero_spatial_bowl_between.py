# cell: lp.spatial.0.stock.k0
"""Pick the black bowl between the plate and the ramekin and place it on the plate (LIBERO-PRO spatial, task 0).

Perception: masks (sam3) back-projected through the depth into the robot base frame, from the scene
camera. There are two black bowls: the one meant is the bowl nearest the midpoint between the plate and
the ramekin. A bowl is too wide for the jaw, so it is held by its rim: the rim is the bowl's highest band
of points, and the fingers straddle the wall where the rim is nearest the robot, the jaw closing along
the robot's x axis, across the wall. The program checks its grasp from the jaw width (again if it closed
on air) and its outcome: after the release the bowl's centre must lie within the plate's extent.
"""

import numpy as np

PROVENANCE = {
    "BOWL": "the cell's intent names 'the black bowl'; the scene's phrases are 'akita black bowl 1' and '2'",
    "SCENE_CAMERA": "chosen: agentview sees the whole table",
    "RIM_BAND_M": "measured: from agentview a bowl's rim points lie within 1 cm of its highest",
    "RIM_GRASP_BELOW_M": "measured: the tool point 1 cm below the rim's top puts the pads across the wall",
    "WALL_INSET_M": "measured: the wall is about 5 mm thick; its middle is 3 mm inside the rim's outer edge",
    "CARRY_Z_M": "chosen: 25 cm above the table clears everything on it",
    "RELEASE_ABOVE_M": "chosen: the bowl's bottom 3 cm above the plate's top when the jaw opens",
    "HOLDING_MIN_WIDTH_M": "measured: the jaw closes to 0.002 m on air and to about 0.008 m across the wall",
    "OPEN_M": "measured: the jaw opens to 0.08 m",
    "ON_PLATE_MARGIN_M": "chosen: the bowl's centre at least 2 cm inside the plate's extent counts as on it",
}

BOWL = "akita black bowl"
PLATE = "plate"
RAMEKIN = "ramekin"
SCENE_CAMERA = "agentview"
ACROSS_X = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]  # tool down, the jaw closing along x
RIM_BAND_M = 0.01
RIM_GRASP_BELOW_M = 0.01
WALL_INSET_M = 0.003
CARRY_Z_M = 0.25
RELEASE_ABOVE_M = 0.03
HOLDING_MIN_WIDTH_M = 0.004
OPEN_M = 0.08
ON_PLATE_MARGIN_M = 0.02
ATTEMPTS = 3


def clouds(api, phrase):
    """{label: points (N, 3) in the base frame} of every mask the phrase finds in the scene camera."""
    frame = api.capture(SCENE_CAMERA)
    depth, K, T = frame["depth"], frame["K"], np.asarray(frame["T_base_cam"])
    found = {}
    for item in api.sam3(phrase):
        rows, cols = np.nonzero(item["mask"])
        z = depth[rows, cols]
        keep = (z > 0) & (z < 5)
        rows, cols, z = rows[keep], cols[keep], z[keep]
        cam = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z, np.ones_like(z)], axis=1)
        found[item["label"]] = (cam @ T.T)[:, :3]
    return found


def one(api, phrase):
    found = clouds(api, phrase)
    if not found:
        raise RuntimeError(f"no {phrase} in view")
    return max(found.values(), key=len)


def the_bowl(api):
    plate, ramekin = one(api, PLATE), one(api, RAMEKIN)
    middle = (plate[:, :2].mean(axis=0) + ramekin[:, :2].mean(axis=0)) / 2
    bowls = clouds(api, BOWL)
    if not bowls:
        raise RuntimeError("no bowl in view")
    label, points = min(bowls.items(), key=lambda kv: np.linalg.norm(kv[1][:, :2].mean(axis=0) - middle))
    api.log("the bowl between plate and ramekin:", label)
    return label, points, plate


def rim_grasp(points):
    """The grasp point on the rim nearest the robot, and the bowl's centre and bottom."""
    top = points[:, 2].max()
    rim = points[points[:, 2] > top - RIM_BAND_M]
    centre = (rim[:, :2].min(axis=0) + rim[:, :2].max(axis=0)) / 2
    near = rim[np.argmin(rim[:, 0])]
    point = np.array([near[0] + WALL_INSET_M, centre[1], top - RIM_GRASP_BELOW_M])
    return point, centre, float(points[:, 2].min())


def run(api):
    for attempt in range(ATTEMPTS):
        label, points, plate = the_bowl(api)
        point, centre, bottom = rim_grasp(points)
        api.grip(OPEN_M)
        here = api.eef()["pos"]
        api.move([here[0], here[1], CARRY_Z_M], ACROSS_X)
        api.move([point[0], point[1], CARRY_Z_M], ACROSS_X)
        api.move(point, ACROSS_X)
        width = api.grip(0.0)
        api.log("jaw closed to", round(width, 4))
        api.move([point[0], point[1], CARRY_Z_M], ACROSS_X)
        if width < HOLDING_MIN_WIDTH_M or api.gripper()["width"] < HOLDING_MIN_WIDTH_M:
            api.log("nothing in the jaw; again")
            continue
        offset = centre - point[:2]  # the bowl's centre from the tool point, as held
        plate_centre = (plate[:, :2].min(axis=0) + plate[:, :2].max(axis=0)) / 2
        tool = plate_centre - offset
        release_z = plate[:, 2].max() + RELEASE_ABOVE_M + (point[2] - bottom)
        api.move([tool[0], tool[1], CARRY_Z_M], ACROSS_X)
        api.move([tool[0], tool[1], release_z], ACROSS_X)
        api.grip(OPEN_M)
        api.move([tool[0], tool[1], CARRY_Z_M], ACROSS_X)
        bowl = clouds(api, BOWL).get(label)
        if bowl is None:
            api.log("the bowl is out of sight")
            return
        where = (bowl[:, :2].min(axis=0) + bowl[:, :2].max(axis=0)) / 2
        low, high = plate[:, :2].min(axis=0), plate[:, :2].max(axis=0)
        on = np.all(where > low + ON_PLATE_MARGIN_M) and np.all(where < high - ON_PLATE_MARGIN_M)
        api.log("after release the bowl is at", np.round(where, 3), "on the plate" if on else "off the plate")
        if on:
            return
