"""The oracle segments only what the cameras show: for every built-in task and every name its brief lists,
sam3's mask is the set of pixels where that thing is visible in the colour image, and each listed name is
visible in at least one of the task's cameras at the start of an episode.

"Visible" is measured from the colour render alone, not from the segmentation the oracle reads: the
thing's geoms (and sites) are painted red, then blue, keeping their own opacity, and the pixels that
change are those where the camera shows it (a marker drawn with alpha 0, or a geom the cameras do not
draw, changes none).
"""

import numpy as np
import pytest

from server.catalog.builtin import TASKS, backend_of
from worker.backends import available, make_backend
from worker.perception import OraclePerception

SIMULATED = ("metaworld", "robosuite")  # LIBERO's names resolve through its BDDL instances: tests/test_libero.py
CHECKED_CAMERAS = 2  # the mask is compared on the first two cameras of each task (all would be slow)
GEOM = 5  # mujoco.mjtObj.mjOBJ_GEOM, the object type in the oracle's pixel codes
MIN_IOU = 0.97


def resolve(model, names: list[str]) -> tuple[list[int], list[int]]:
    """The geoms and sites a task's name list stands for (as the oracle's labels give them: a geom, the
    geoms directly on a body, a site)."""
    geoms, sites = set(), set()
    for name in names:
        kind, _, element = name.partition(":")
        if kind == "geom":
            geoms.add(model.geom(element).id)
        elif kind == "body":
            body = model.body(element).id
            geoms |= {g for g in range(model.ngeom) if model.geom_bodyid[g] == body}
        elif kind == "site":
            sites.add(model.site(element).id)
        else:
            raise AssertionError(f"unknown name kind in {name!r}")
    return sorted(geoms), sorted(sites)


def painted(backend, cam: str, geoms: list[int], sites: list[int], colour) -> np.ndarray:
    model = backend.model
    saved = model.geom_rgba.copy(), model.geom_matid.copy(), model.site_rgba.copy(), model.site_matid.copy()
    for ids, rgba, matid in ((geoms, model.geom_rgba, model.geom_matid), (sites, model.site_rgba, model.site_matid)):
        for i in ids:
            alpha = model.mat_rgba[matid[i], 3] if matid[i] >= 0 else rgba[i, 3]
            matid[i], rgba[i] = -1, (*colour, alpha)
    try:
        return backend.capture(cam)["rgb"].astype(np.int16)
    finally:
        model.geom_rgba[:], model.geom_matid[:], model.site_rgba[:], model.site_matid[:] = saved


def visible_pixels(backend, cam: str, geoms: list[int], sites: list[int]) -> np.ndarray:
    red, blue = (painted(backend, cam, geoms, sites, colour) for colour in ((1, 0, 0), (0, 0, 1)))
    return np.any(red != blue, axis=-1)


def oracle_mask(oracle: OraclePerception, frame: dict, phrase: str) -> np.ndarray:
    found = oracle.masks(frame, phrase)
    assert len(found) <= 1 and all(m["label"] == phrase for m in found), found  # a listed name is exact
    return found[0]["mask"] if found else np.zeros(frame["rgb"].shape[:2], bool)


def seen_through(backend, frame: dict) -> np.ndarray:
    """Pixels whose nearest surface is a translucent geom: what lies behind changes colour there too."""
    model = backend.model
    alpha = np.where(model.geom_matid >= 0, model.mat_rgba[model.geom_matid, 3], model.geom_rgba[:, 3])
    translucent = [(int(GEOM) << 24) | g for g in np.flatnonzero((alpha > 0) & (alpha < 1))]
    return np.isin(frame["segmentation"], translucent)


@pytest.mark.parametrize("task", [t for t in TASKS if backend_of(t) in SIMULATED], ids=lambda t: t.id)
def test_every_listed_name_is_what_the_cameras_show_of_that_thing(task):
    if backend_of(task) not in available():
        pytest.skip(f"the {backend_of(task)} backend is not installed here")
    backend = make_backend(backend_of(task), task.env_name, 51, horizon=task.horizon, cameras=task.cameras,
                           scene={})
    oracle = OraclePerception(task.objects)
    try:
        for phrase, names in task.objects.items():
            geoms, sites = resolve(backend.model, names)
            shown = 0
            for index, cam in enumerate(task.cameras):
                frame = backend.capture(cam)
                mask = oracle_mask(oracle, frame, phrase)
                shown += int(mask.sum())
                if index >= CHECKED_CAMERAS:
                    if shown:
                        break
                    continue
                visible = visible_pixels(backend, cam, geoms, sites) & ~seen_through(backend, frame)
                union = int((mask | visible).sum())
                iou = (mask & visible).sum() / union if union else 1.0
                assert iou >= MIN_IOU, (f"{task.id}: sam3({phrase!r}) on {cam}: {mask.sum()} px, the camera "
                                        f"shows {visible.sum()} px of it (IoU {iou:.2f})")
            assert shown, f"{task.id}: the brief lists {phrase!r}, which no camera shows"
    finally:
        backend.close()
