"""RGB-D capture from MuJoCo cameras with intrinsics and extrinsics, headless and fast."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from worker.backends.render import OffscreenRenderer

# MuJoCo cameras look down -z with y up; the API reports OpenCV axes (x right, y down, z forward).
MUJOCO_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


class CameraRig:
    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, *, base_body: str | None, size: int = 256):
        self.model, self.data, self.size = model, data, size
        self.base_body = base_body
        self.renderer = OffscreenRenderer(model, size)

    def intrinsics(self, cam_id: int) -> np.ndarray:
        f = 0.5 * self.size / math.tan(math.radians(self.model.cam_fovy[cam_id]) / 2)
        c = (self.size - 1) / 2
        return np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])

    def base_from_world(self) -> np.ndarray:
        if self.base_body is None:
            return np.eye(4)
        body = self.data.body(self.base_body)
        world_base = np.eye(4)
        world_base[:3, :3] = body.xmat.reshape(3, 3)
        world_base[:3, 3] = body.xpos
        return np.linalg.inv(world_base)

    def extrinsics(self, cam_id: int) -> np.ndarray:
        world_cam = np.eye(4)
        world_cam[:3, :3] = self.data.cam_xmat[cam_id].reshape(3, 3) @ MUJOCO_TO_OPENCV
        world_cam[:3, 3] = self.data.cam_xpos[cam_id]
        return self.base_from_world() @ world_cam

    def rgb(self, cam: str) -> np.ndarray:
        return self.renderer.rgb(self.data, self.model.camera(cam).id)

    def capture(self, cam: str) -> dict:
        cam_id = self.model.camera(cam).id
        rgb = self.renderer.rgb(self.data, cam_id)
        depth, ids = self.renderer.depth_and_segmentation(self.data, cam_id)
        segmentation, labels = self._codes(ids)
        return {
            "cam": cam,
            "rgb": rgb,
            "depth": depth,
            "K": self.intrinsics(cam_id),
            "T_base_cam": self.extrinsics(cam_id),
            "segmentation": segmentation,
            "labels": labels,
        }

    def _codes(self, ids: np.ndarray) -> tuple[np.ndarray, dict[int, set[str]]]:
        """Per-pixel codes (object type << 24 | id; -1 for none) and the names each code answers to."""
        codes = np.where(ids[..., 1] >= 0, (ids[..., 1].astype(np.int64) << 24) | ids[..., 0], -1)
        return codes, {int(code): self._names(int(code)) for code in np.unique(codes) if code >= 0}

    def _names(self, code: int) -> set[str]:
        kind, index = code >> 24, code & 0xFFFFFF
        if kind == mujoco.mjtObj.mjOBJ_GEOM:
            body = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, self.model.geom_bodyid[index])
            geom = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, index)
            return {f"{kind}:{name}" for kind, name in (("geom", geom), ("body", body)) if name}
        name = mujoco.mj_id2name(self.model, kind, index)
        return {f"{mujoco.mjtObj(kind).name[6:].lower()}:{name}"} if name else set()

    def close(self) -> None:
        """The render context stays cached for the next episode of the same task."""
