"""Scripted demonstrators for LIBERO / LIBERO-PRO tasks, standing in for LIBERO's human demonstrations
(whose files live on a model hub these machines cannot reach).

A script reads the task's goal from its own BDDL (`parsed_problem["goal_state"]`) and the scene from
privileged simulator state (object and fixture poses, their collision geometry), then drives the arm
with the backend's own `move` and `grip`, so a demonstration moves the way a policy program on the API
moves. Goals it can do:
- (On|In obj target): pick obj (top-down; a bowl by its rim) and release it above target (an object,
  or a region site such as basket_1_contain_region or flat_stove_1_cook_region);
- (Open drawer_region): pinch the drawer's handle from the front and pull it out.
Every control step is recorded through `backend.observer` in the robomimic/LIBERO layout (worker/demos/
hdf5.py): robot signals in the API's frames (robot0's base), the flat state [time, qpos, qvel], the
views OpenGL-flipped as LIBERO stores them, and the action with its gripper column the jaw command
held (-1 open, +1 close). A demonstration counts only if the task's own `check_success()` held.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from worker.backends.base import EpisodeEnded
from worker.backends.cameras import CameraRig
from worker.backends.libero import BASE_BODY, JAW_OPEN_M, VISUAL_GEOM_GROUPS, LiberoBackend
from worker.demos.hdf5 import Episode

SETTLE_STEPS = 5
DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # tool z down, jaw closing along y
CARRY_Z_M = 0.30  # the tool's height while carrying (robot base frame: the table top is near z = 0)
APPROACH_M = 0.10
GRASP_DEPTH_M = 0.03  # the tool point this far below an object's top (or above its bottom, if lower)
RIM_WIDTH_M = 0.075  # objects wider than this across both axes are grasped by the rim (bowls)
RIM_INSET_M = 0.012
RELEASE_ABOVE_M = 0.05  # the held object's bottom this far above the target's top when the jaw opens
HANDLE_PULL_M = 0.17  # past LIBERO's "open" (drawer joint < -0.14) to the end of its travel (-0.16)


class _Failed(Exception):
    """The script gave up (nothing in the jaw after a grasp)."""


# --- scene geometry (privileged) ---------------------------------------------------------------
def _subtree(model: mujoco.MjModel, root: int) -> set[int]:
    bodies = {root}
    for body in range(model.nbody):
        ancestor = body
        while ancestor not in bodies and ancestor != 0:
            ancestor = model.body_parentid[ancestor]
        if ancestor in bodies:
            bodies.add(body)
    return bodies


def _box(backend: LiberoBackend, bodies: set[int], collision_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The axis-aligned box (base frame) around the collision geoms of these bodies."""
    m, d = backend.model, backend.data
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    for g in range(m.ngeom):
        if m.geom_bodyid[g] not in bodies or (collision_only and m.geom_group[g] != 0):
            continue
        aabb = m.geom_aabb[g]
        world = (d.geom_xmat[g].reshape(3, 3) @ (corners * aabb[3:] + aabb[:3]).T).T + d.geom_xpos[g]
        base = np.array([backend._to_base(p)[0] for p in world])
        lo, hi = np.minimum(lo, base.min(0)), np.maximum(hi, base.max(0))
    if not np.all(np.isfinite(lo)):
        raise ValueError("no collision geometry")
    return lo, hi


class _Scene:
    def __init__(self, backend: LiberoBackend):
        self.b = backend
        self.inner = backend.env.env

    def object_box(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        obj = self.inner.objects_dict.get(name) or self.inner.fixtures_dict.get(name)
        return _box(self.b, _subtree(self.b.model, self.b.model.body(obj.root_body).id))

    def rim(self, name: str, radial: bool = True) -> tuple[np.ndarray, float]:
        """The top of a bowl's wall where it is nearest the robot's base (its outermost collision geoms), and
        the heading from the base to the bowl: the jaw closes along it, across the wall there. Not radial:
        where the wall is nearest along x, the jaw closing along x."""
        m, d = self.b.model, self.b.data
        obj = self.inner.objects_dict[name]
        bodies = _subtree(m, m.body(obj.root_body).id)
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies and m.geom_group[g] == 0]
        centres = np.array([self.b._to_base(d.geom_xpos[g].copy())[0] for g in geoms])
        axis = centres[:, :2].mean(axis=0)
        radius = np.linalg.norm(centres[:, :2] - axis, axis=1)
        ring = centres[radius > 0.8 * radius.max()]
        near = ring[np.argmin(np.linalg.norm(ring[:, :2], axis=1) if radial else ring[:, 0])]
        heading = math.atan2(axis[1], axis[0]) if radial else 0.0
        inward = np.array([math.cos(heading), math.sin(heading), 0.0])
        return near + inward * (RIM_INSET_M / 3) + [0.0, 0.0, 0.004], heading  # 1.5 cm below the rim top

    def site(self, name: str) -> np.ndarray:
        return self.b._to_base(self.b.data.site(name).xpos.copy())[0]

    def target(self, name: str) -> tuple[np.ndarray, float]:
        """Where to release above a goal's target, and the target's top height."""
        if name in self.inner.objects_dict or name in self.inner.fixtures_dict:
            lo, hi = self.object_box(name)
            return (lo + hi) / 2, float(hi[2])
        site = self.site(name)  # a region: e.g. basket_1_contain_region, flat_stove_1_cook_region
        owner = next((o for o in (*self.inner.objects_dict, *self.inner.fixtures_dict) if name.startswith(o + "_")), None)
        top = float(self.object_box(owner)[1][2]) if owner else float(site[2])
        return site, top


# --- recording ----------------------------------------------------------------------------------
class _Recorder:
    def __init__(self, backend: LiberoBackend, cameras: list[str], image_size: int, episode: Episode):
        self.backend, self.cameras, self.episode = backend, cameras, episode
        self.view_data = mujoco.MjData(backend.model)
        self.rig = None
        if cameras:
            self.rig = CameraRig(backend.model, self.view_data, base_body=BASE_BODY, size=image_size)
            self.rig.renderer.option.geomgroup[:] = VISUAL_GEOM_GROUPS
            self.rig.renderer.option.sitegroup[:] = 0

    def observe(self) -> dict[str, np.ndarray]:
        b = self.backend
        obs = b.robot_observation()
        if self.cameras:
            data, view = b.data, self.view_data
            view.time, view.qpos[:], view.qvel[:] = data.time, data.qpos, data.qvel
            mujoco.mj_forward(b.model, view)
            for cam in self.cameras:
                obs[f"{cam}_image"] = np.flipud(self.rig.rgb(cam))  # row 0 at the bottom, as LIBERO stores images
        return obs

    def __call__(self, action: np.ndarray) -> None:
        self._finish_previous()
        recorded = np.array(action, dtype=np.float64)
        recorded[6] = -float(np.asarray(self.backend.gripper_model.current_action, dtype=float).ravel()[0])
        self.episode.add(action=recorded, state=self.backend.env.get_sim_state(), reward=0.0, obs=self.observe())

    def _finish_previous(self) -> None:
        if len(self.episode):
            self.episode.rewards[-1] = float(self.backend.env.check_success())

    def finish(self) -> None:
        self._finish_previous()


# --- motions ------------------------------------------------------------------------------------
def _yaw_down(yaw: float) -> np.ndarray:
    """Top-down, the jaw closing along (cos yaw, sin yaw, 0)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def pick(b: LiberoBackend, scene: _Scene, name: str) -> np.ndarray:
    """Grasp an object from above; returns the object's bottom centre relative to the tool point."""
    lo, hi = scene.object_box(name)
    centre = (lo + hi) / 2
    size = hi - lo
    b.grip(JAW_OPEN_M)
    tool = b.eef()["pos"]
    b.move([tool[0], tool[1], max(tool[2], CARRY_Z_M)], DOWN)
    if min(size[0], size[1]) > RIM_WIDTH_M:  # a bowl: the fingers straddle the near wall of its rim,
        def grasps():                            # across it from the base, else along x (where it is now)
            for radial in (True, False):
                point, heading = scene.rim(name, radial)
                yield point, _yaw_down(heading)
    else:
        def grasps():
            point = np.array([centre[0], centre[1], max(hi[2] - GRASP_DEPTH_M, lo[2] + 0.015)])
            yield point, DOWN if size[1] <= size[0] else _yaw_down(0.0)  # close across the narrower side
    for point, R in grasps():
        b.move([point[0], point[1], point[2] + APPROACH_M], R)
        b.move(point, R)
        if b.grip(0.0) < 0.002:
            b.grip(JAW_OPEN_M)
            b.move([point[0], point[1], point[2] + APPROACH_M], R)
            continue
        lo, hi = scene.object_box(name)  # as held now
        b.move([point[0], point[1], CARRY_Z_M], R)
        if b.gripper()["width"] < 0.002:  # slipped out on the way up
            b.grip(JAW_OPEN_M)
            continue
        return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]) - b.eef()["pos"] \
            + [0.0, 0.0, CARRY_Z_M - point[2]]
    raise _Failed(f"nothing in the jaw after grasping {name}")


def place(b: LiberoBackend, scene: _Scene, target: str, held: np.ndarray) -> None:
    """Release the held object (its bottom centre at `held` from the tool point) above the target."""
    point, top = scene.target(target)
    R = b.tool_rotation()
    tool = np.array([point[0] - held[0], point[1] - held[1], top + RELEASE_ABOVE_M - held[2]])
    b.move([tool[0], tool[1], CARRY_Z_M], R)
    b.move(tool, R)
    b.grip(JAW_OPEN_M)
    b.move([tool[0], tool[1], CARRY_Z_M], R)


def open_drawer(b: LiberoBackend, scene: _Scene, region: str) -> None:
    """Pinch the handle of the drawer `region` names (e.g. wooden_cabinet_1_middle_region) and pull."""
    owner = next(o for o in scene.inner.fixtures_dict if region.startswith(o + "_"))
    level = region[len(owner) + 1:].removesuffix("_region")  # top, middle, bottom
    m = b.model
    drawer = next(i for i in range(m.nbody) if m.body(i).name == f"{owner}_cabinet_{level}")
    joint = m.body_jntadr[drawer]
    axis_world = b.data.xmat[drawer].reshape(3, 3) @ m.jnt_axis[joint]
    _, Rb = b._base()
    outward = -(Rb.T @ axis_world)  # the drawer opens towards negative joint travel
    outward[2] = 0.0
    outward /= np.linalg.norm(outward)
    # the handle: the drawer's collision geoms farthest out along `outward`
    bodies = {drawer}
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies and m.geom_group[g] == 0]
    centres = np.array([b._to_base(b.data.geom_xpos[g].copy())[0] for g in geoms])
    reach = centres @ outward
    handle = centres[reach > reach.max() - 0.01].mean(axis=0)
    # tool z into the drawer (-outward), the jaw closing vertically across the horizontal bar
    z = -outward
    x = np.array([0.0, 0.0, 1.0])
    y = np.cross(z, x)
    R = np.column_stack([x, y, z])
    b.grip(JAW_OPEN_M)
    tool = b.eef()["pos"]
    b.move([tool[0], tool[1], max(tool[2], handle[2] + 0.1)], R)
    b.move(handle + outward * APPROACH_M + [0.0, 0.0, 0.0], R)
    b.move(handle + outward * 0.005, R)
    b.grip(0.0)
    for fraction in np.linspace(0.25, 1.0, 4):
        b.move(handle + outward * (0.005 + HANDLE_PULL_M * fraction), R)
    b.grip(JAW_OPEN_M)
    b.move(b.eef()["pos"] + outward * 0.05, R)


def run_goal(b: LiberoBackend) -> None:
    scene = _Scene(b)
    for state in scene.inner.parsed_problem["goal_state"]:
        predicate = state[0].lower()
        if predicate in ("on", "in") and len(state) == 3:
            held = pick(b, scene, state[1])
            place(b, scene, state[2], held)
        elif predicate == "open" and len(state) == 2:
            open_drawer(b, scene, state[1])
        else:
            raise ValueError(f"no scripted demonstrator for the goal {state}")


def demonstrate(env_name: str, seed: int, *, cameras: list[str], image_size: int = 128, max_steps: int = 600,
                scene: dict | None = None) -> Episode:
    backend = LiberoBackend(env_name, seed, horizon=max_steps, cameras=cameras, scene=scene or {})
    backend.stop_on_success = True
    episode = Episode(model_file=backend.env.sim.model.get_xml(), seed=seed)
    recorder = _Recorder(backend, cameras, image_size, episode)
    backend.observer = recorder
    try:
        try:
            run_goal(backend)
        except EpisodeEnded as ended:
            if ended.reason != "success":
                raise
        if backend.succeeded:
            episode.success = True
            backend._hold = backend._world_pose()
            for _ in range(SETTLE_STEPS):
                try:
                    backend._advance(lambda: backend._step(*backend._hold))
                except EpisodeEnded as ended:
                    if ended.reason != "success":
                        break
    except (EpisodeEnded, _Failed):
        pass
    finally:
        recorder.finish()
        backend.observer = None
        if recorder.rig is not None:
            recorder.rig.close()
        backend.close()
    return episode
