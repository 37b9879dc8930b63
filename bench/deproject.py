"""Deprojection against the simulator: for every built-in task and camera, the point `deproject(u, v)`
returns (from the captured 256x256 depth, K and T_base_cam, as the API serves it) against the first
surface `mujoco.mj_ray` meets along the same pixel's ray beyond the near clipping plane (the geom
groups the capture drew; a camera mounted inside a link, like Meta-World's behindGripper, sees
through it because the renderer clips what is nearer), over a 16x16 grid of pixels. Large errors are silhouette pixels, where the pixel's depth belongs to
one surface and its exact ray grazes another.

    .venv/bin/python bench/deproject.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import worker  # noqa: E402,F401  (sets MUJOCO_GL before mujoco is imported)
import mujoco  # noqa: E402
from server.catalog.builtin import TASKS  # noqa: E402
from worker.backends import available, make_backend  # noqa: E402
from server.catalog.builtin import backend_of  # noqa: E402
from worker.perception import deproject  # noqa: E402

GRID = np.linspace(8, 248, 16)
SEED = 51


def world_from_base(backend) -> np.ndarray:
    body = backend.data.body(getattr(backend, "base_body", "base"))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = body.xmat.reshape(3, 3), body.xpos
    return T


def first_drawn_surface(backend, origin, ray, groups, near: float) -> float | None:
    """Distance along the ray to the first surface at or beyond the near plane, or None."""
    travelled = 0.0
    while True:
        distance = mujoco.mj_ray(backend.model, backend.data, origin + travelled * ray, ray, groups, 1, -1,
                                 np.zeros(1, np.int32))
        if distance < 0:
            return None
        travelled += distance
        if travelled >= near:
            return travelled
        travelled += 1e-5  # step through the clipped surface


def errors_for(backend, cam: str) -> list[float]:
    frame = backend.capture(cam)
    world = world_from_base(backend)
    K, T = frame["K"], world @ frame["T_base_cam"]
    groups = backend._rig.renderer.option.geomgroup  # what the capture drew
    near = backend.model.vis.map.znear * backend.model.stat.extent
    errors = []
    for v in GRID:
        for u in GRID:
            try:
                point = world @ np.append(deproject(frame, u, v), 1.0)
            except ValueError:  # no surface within range at this pixel
                continue
            ray = T[:3, :3] @ np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0])
            ray /= np.linalg.norm(ray)
            distance = first_drawn_surface(backend, T[:3, 3], ray, np.asarray(groups, np.uint8), near)
            if distance is not None:
                errors.append(float(np.linalg.norm(point[:3] - (T[:3, 3] + distance * ray))))
    return errors


def main() -> None:
    print(f"{'task':<24} {'camera':<20} {'pixels':>6} {'median mm':>10} {'p95 mm':>8} {'<= 2 mm':>8} {'max mm':>8}")
    everything = []
    for task in [t for t in TASKS if backend_of(t) in available()]:  # this environment's (LIBERO's: .venv-libero)
        backend = make_backend(backend_of(task), task.env_name, SEED, horizon=10, cameras=task.cameras, scene={})
        try:
            for cam in task.cameras:
                errors = np.array(errors_for(backend, cam)) * 1000
                everything.extend(errors)
                print(f"{task.id:<24} {cam:<20} {len(errors):>6} {np.median(errors):>10.2f} "
                      f"{np.percentile(errors, 95):>8.2f} {np.mean(errors <= 2.0):>8.1%} {errors.max():>8.2f}")
        finally:
            backend.close()
    everything = np.array(everything)
    print(f"\nall: {len(everything)} pixels, median {np.median(everything):.2f} mm, "
          f"p95 {np.percentile(everything, 95):.2f} mm, max {everything.max():.2f} mm, "
          f"share within 2 mm {np.mean(everything <= 2.0):.1%}")


if __name__ == "__main__":
    main()
