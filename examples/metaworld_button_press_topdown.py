# cell: mw.button-press-topdown.stock.k0
"""Press the button from the top: find the button's top face, come down on it from above, press.

The program checks its own outcome from depth: after pressing it looks again, and presses harder if
the button's top has not gone down.
"""

import numpy as np

PROVENANCE = {
    "PRESS_M": "measured: the button travels about 9 cm; pressing 10 cm below its top bottoms it out",
    "ABOVE_M": "chosen: clears the button box by 10 cm on the way in",
    "PRESSED_M": "chosen: the top must sink at least 2 cm",
}

CAMERA = "corner"
ABOVE_M = 0.1
PRESS_M = 0.1
PRESSED_M = 0.02


def button_top(api):
    frame = api.capture(CAMERA)
    found = api.sam3("button")
    if not found:
        raise RuntimeError("no button in view")
    rows, cols = np.nonzero(found[0]["mask"])
    depth, K, T = frame["depth"], frame["K"], frame["T_base_cam"]
    z = depth[rows, cols]
    cam = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z, np.ones_like(z)], axis=1)
    points = (cam @ T.T)[:, :3]
    top = points[points[:, 2] > points[:, 2].max() - 0.01]  # the top face
    return np.array([*np.median(top[:, :2], axis=0), points[:, 2].max()])


def run(api):
    top = button_top(api)
    api.log("button top", np.round(top, 3))
    api.grip(0.0)  # a closed jaw presses with its tips
    api.move([top[0], top[1], top[2] + ABOVE_M])
    for depth in (PRESS_M, PRESS_M + 0.02):
        api.move([top[0], top[1], top[2] - depth])
        api.move([top[0], top[1], top[2] + 0.03])
        if button_top(api)[2] < top[2] - PRESSED_M:
            return
