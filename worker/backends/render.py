"""Offscreen MuJoCo rendering whose GL and render contexts outlive an episode.

Making a render context uploads the model's meshes and textures (~0.4 s with llvmpipe) and the first
frame compiles shaders (~0.4 s more). Every seed of a task builds a new MjModel from the same assets,
so contexts are kept per model *content* and reused by the next episode of the same task.

An EGL context can be current in one thread only, so each thread keeps its own (the server distils
uploads in its request threads). At exit the main thread frees its own; contexts still bound to a
live thread are left for the process's end to reclaim.
"""

from __future__ import annotations

import atexit
import hashlib
import threading
from collections import OrderedDict

import mujoco
import numpy as np
from mujoco import gl_context

MAX_CONTEXTS = 8  # a task needs two (API frames and the episode video); workers switch between tasks


def _content_key(model: mujoco.MjModel, size: int) -> str:
    digest = hashlib.blake2b(digest_size=16)
    for array in (model.tex_data, model.tex_width, model.tex_height, model.mesh_vert, model.mesh_face,
                  model.hfield_data, model.skin_vert):
        digest.update(np.ascontiguousarray(array).tobytes())
    return f"{size}:{digest.hexdigest()}"


class _Contexts(threading.local):
    def __init__(self):
        self._cache: OrderedDict[str, tuple] = OrderedDict()

    def get(self, model: mujoco.MjModel, size: int):
        key = _content_key(model, size)
        if key in self._cache:
            self._cache.move_to_end(key)
            gl, mjr = self._cache[key]
            gl.make_current()
            return gl, mjr
        gl = gl_context.GLContext(size, size)
        if not self._cache:  # after mujoco's EGL module registered its own exit hook, so this runs first
            atexit.register(self.free_all)  # a thread-local: at exit this frees the main thread's contexts
        gl.make_current()
        model.vis.quality.offsamples = 0  # read when the context is made: no multisampling
        mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, mjr)
        mjr.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._cache[key] = (gl, mjr)
        while len(self._cache) > MAX_CONTEXTS:
            _, (old_gl, old_mjr) = self._cache.popitem(last=False)
            old_gl.make_current()  # a render context must be freed in its own GL context
            old_mjr.free()
            old_gl.free()
        gl.make_current()
        return gl, mjr

    def free_all(self) -> None:
        while self._cache:
            _, (gl, mjr) = self._cache.popitem()
            gl.make_current()
            mjr.free()
            gl.free()


_contexts = _Contexts()


class OffscreenRenderer:
    """RGB, and metric depth with segmentation from one further pass, for a model's cameras."""

    def __init__(self, model: mujoco.MjModel, size: int):
        if size > model.vis.global_.offwidth or size > model.vis.global_.offheight:
            raise ValueError(f"{size}px frames exceed the model's offscreen buffer")
        self.model, self.size = model, size
        self.gl, self.mjr = _contexts.get(model, size)
        self.scene = mujoco.MjvScene(model, maxgeom=2 * (model.ngeom + model.nsite) + 500)  # room for decor
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.option = mujoco.MjvOption()
        self.rect = mujoco.MjrRect(0, 0, size, size)
        extent = model.stat.extent
        near, far = np.float32(model.vis.map.znear * extent), np.float32(model.vis.map.zfar * extent)
        c, d = -(far + near) / (far - near), -(np.float32(2) * far * near) / (far - near)
        self._c, self._d = np.float32(-0.5) * c - np.float32(0.5), np.float32(-0.5) * d  # reversed Z

    def _draw(self, data: mujoco.MjData, cam_id: int, segment: bool) -> None:
        camera = mujoco.MjvCamera()
        camera.type, camera.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, cam_id
        mujoco.mjv_updateScene(self.model, data, self.option, None, camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segment
        self.scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segment
        self.gl.make_current()
        mujoco.mjr_render(self.rect, self.scene, self.mjr)

    def rgb(self, data: mujoco.MjData, cam_id: int) -> np.ndarray:
        self._draw(data, cam_id, segment=False)
        out = np.empty((self.size, self.size, 3), np.uint8)
        mujoco.mjr_readPixels(out, None, self.rect, self.mjr)
        return np.flipud(out).copy()

    def depth_and_segmentation(self, data: mujoco.MjData, cam_id: int) -> tuple[np.ndarray, np.ndarray]:
        """Metric depth (HxW float32) and (object id, object type) per pixel (HxWx2, -1 for none)."""
        self._draw(data, cam_id, segment=True)
        colours = np.empty((self.size, self.size, 3), np.uint8)
        zbuffer = np.empty((self.size, self.size), np.float32)
        mujoco.mjr_readPixels(colours, zbuffer, self.rect, self.mjr)
        depth = (self._d / (zbuffer.astype(np.float64) + self._c)).astype(np.float32)
        ids = colours.astype(np.uint32)
        segid = ids[..., 0] + (ids[..., 1] << 8) + (ids[..., 2] << 16)
        lookup = np.full((self.scene.ngeom + 1, 2), -1, np.int32)
        for geom in self.scene.geoms[:self.scene.ngeom]:
            if geom.segid != -1:
                lookup[geom.segid + 1] = (geom.objid, geom.objtype)
        return np.flipud(depth).copy(), np.flipud(lookup[np.minimum(segid, self.scene.ngeom)]).copy()
