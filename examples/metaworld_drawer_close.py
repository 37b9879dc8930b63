# cell: mw.drawer-close.stock.k0
"""Close the drawer: find its handle, come down in front of it, push it home away from the robot.

The program checks its own outcome: it looks again and pushes once more if the handle has not gone
back far enough.
"""

import numpy as np

PROVENANCE = {
    "PUSH_M": "measured: the open drawer sticks out about 0.15 m; pushing 0.2 m past the handle closes it",
    "FRONT_M": "chosen: the tool comes down 5 cm in front of the handle, clear of it",
    "CLOSED_M": "chosen: the handle must go back at least 0.1 m",
}

CAMERA = "corner"
ABOVE_M = 0.15
FRONT_M = 0.05
PUSH_M = 0.2
CLOSED_M = 0.1


def locate(api, query):
    frame = api.capture(CAMERA)
    found = api.sam3(query)
    if not found:
        raise RuntimeError(f"no {query} in view")
    rows, cols = np.nonzero(found[0]["mask"])
    depth, K, T = frame["depth"], frame["K"], frame["T_base_cam"]
    z = depth[rows, cols]
    cam = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z, np.ones_like(z)], axis=1)
    return np.median(cam @ T.T, axis=0)[:3]


def push(api, handle):
    api.grip(0.0)
    api.move([handle[0], handle[1] - FRONT_M, handle[2] + ABOVE_M])
    api.move([handle[0], handle[1] - FRONT_M, handle[2]])
    api.move_path([[handle[0], handle[1] - FRONT_M + PUSH_M * f, handle[2]] for f in (0.25, 0.5, 0.75, 1.0)])


def run(api):
    start = locate(api, "drawer handle")
    api.log("handle at", np.round(start, 3))
    for attempt in range(3):
        push(api, locate(api, "drawer handle") if attempt else start)
        api.move([start[0], start[1] - FRONT_M, start[2] + ABOVE_M])
        now = locate(api, "drawer handle")
        api.log("handle moved", round(float(now[1] - start[1]), 3))
        if now[1] - start[1] >= CLOSED_M:
            return
