# cell: mw.drawer-open.stock.k0
"""Open the drawer: find its handle in an RGB-D frame, hook the open jaw over it, pull towards the robot.

The program checks its own outcome: it looks again and pulls once more if the handle has not come
out far enough.
"""

import numpy as np

PROVENANCE = {
    "PULL_M": "measured: the drawer runs about 0.15 m; pulling 0.2 m past the handle opens it fully",
    "HOOK_BELOW_M": "measured: the jaw hooks the handle when the tool point is 1-2 cm below its centre",
    "OPENED_M": "chosen: the handle must come at least 0.1 m towards the robot",
}

CAMERA = "corner"
ABOVE_M = 0.15
HOOK_BELOW_M = 0.015
PULL_M = 0.2
OPENED_M = 0.1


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


def pull(api, handle):
    api.grip(0.1)
    api.move([handle[0], handle[1], handle[2] + ABOVE_M])
    api.move([handle[0], handle[1], handle[2] - HOOK_BELOW_M])
    api.move_path([[handle[0], handle[1] - PULL_M * f, handle[2] - HOOK_BELOW_M] for f in (0.25, 0.5, 0.75, 1.0)])
    api.move([handle[0], handle[1] - PULL_M, handle[2] + ABOVE_M])


def run(api):
    start = locate(api, "drawer handle")
    api.log("handle at", np.round(start, 3))
    for attempt in range(3):
        pull(api, locate(api, "drawer handle") if attempt else start)
        now = locate(api, "drawer handle")
        api.log("handle moved", round(float(start[1] - now[1]), 3))
        if start[1] - now[1] >= OPENED_M:
            return
