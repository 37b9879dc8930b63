"""Scripted demonstrators for LIBERO / LIBERO-PRO tasks, standing in for LIBERO's human demonstrations
(whose files live on a model hub these machines cannot reach).

A script reads the task's goal from its own BDDL (`parsed_problem["goal_state"]`) and the scene from
privileged simulator state (object and fixture poses, their collision geometry), then drives the arm
with the backend's own `move` and `grip`, so a demonstration moves the way a policy program on the API
moves. Goals it can do:
- (On|In obj target): pick obj (top-down; a bowl by its rim) and release it above target (an object,
  or a region site such as basket_1_contain_region or flat_stove_1_cook_region);
- (Open drawer_region): pinch the drawer's handle from the front and pull it out;
- (In obj drawer_region): open that drawer first if it is shut, then lower obj into it;
- (On obj main_table_<name>_region): slide obj along the table there, pushed by the open fingers;
- (On obj region) where the region's site is tilted (a wine rack's shelf): lean the held object 20 degrees
  towards the side the site faces and set its bottom down in the region;
- (Turnon stove): grasp the knob's ridge from above and twist it (LIBERO: on past 0.5 rad).
The carrying height clears whatever stands between pick and place (a cabinet, a rack) under the held
object. `script(goal_state)` says which motions a goal takes, without a simulator.
Every control step is recorded through `backend.observer` in the robomimic/LIBERO layout (worker/demos/
hdf5.py): robot signals in the API's frames (robot0's base), the flat state [time, qpos, qvel], the
views OpenGL-flipped as LIBERO stores them, and the action with its gripper column the jaw command
held (-1 open, +1 close). A demonstration counts only if the task's own `check_success()` held.
"""

from __future__ import annotations

import math
import re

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
LIBERO_OPEN_BELOW = -0.14  # a wooden cabinet's drawer joint: LIBERO's "open"
TALL_RATIO = 2.5  # an object this many times taller than wide (a bottle) is held deeper, where it is stiffer
TALL_GRASP_DEPTH_M = 0.04  # below its top (the palm sits ~5 cm above the tool point)
CLEARANCE_M = 0.04  # the held object's bottom this far above anything between pick and place
DRAWER_RELEASE_M = 0.02  # the held object's bottom above the drawer region's floor when the jaw opens
LEAN_RAD = math.radians(60)  # a bottle laid along a wine rack's groove (it slides down to the region)
LEAN_OUT_M = 0.05  # its bottom this far out from the tilted site along the site's normal
PUSH_TOLERANCE_M = 0.012  # a pushed object's centre this near the region's centre
PUSH_BEHIND_M = 0.025  # the fingers start this far behind the pushed object's edge
PUSH_TRIES = 4
PUSH_LEAN_RAD = math.radians(30)  # the fingers point down and back under the hand, which leans forward
HAND_ROOM_M = 0.05  # the hand's half-depth and a margin: closer to a wall than this, a pushing hand leans
PUSH_HEIGHT_M = 0.012  # the tool point above the pushed object's bottom
KNOB_TURN_RAD = 1.0  # LIBERO's flat stove is on from 0.5 rad; its range ends at 2.1
SPOT_MARGIN_M = 0.01  # a set-down spot's clearance around the object's footprint
REACH_M = (0.40, 0.70)  # from the base's axis: where a set-down spot may be
TABLES = ("main_table", "kitchen_table", "living_room_table", "study_table", "floor")
DRAWER_REGION = re.compile(r"cabinet_\d+_(top|middle|bottom)_region$")
TABLE_REGION = re.compile(r"^main_table_\w+_region$")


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

    def site_frame(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """A region site's position and the normal LIBERO's `under` measures heights along (its
        rotation's third row: it computes mat @ (p - site)), both in the base frame."""
        site = self.b.data.site(name)
        _, Rb = self.b._base()
        return self.b._to_base(site.xpos.copy())[0], Rb.T @ site.xmat.reshape(3, 3)[2]

    def tilted(self, name: str) -> bool:
        if name not in self.inner.object_sites_dict:
            return False
        return self.site_frame(name)[1][2] < math.cos(math.radians(20))

    def region_floor(self, name: str) -> float:
        """The bottom of a region's box as LIBERO's `in_box` reads it (|mat @ size| about the site)."""
        site = self.b.data.site(name)
        half = np.abs(site.xmat.reshape(3, 3) @ np.asarray(self.inner.object_sites_dict[name].size))
        return float(self.site(name)[2] - half[2])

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


def _jaw_flip_nearest(R: np.ndarray, now: np.ndarray) -> np.ndarray:
    """R, or R turned half a turn about the tool's z (the same grasp: the jaw is symmetric), whichever is
    the smaller turn from `now`."""
    flipped = R @ np.diag([-1.0, -1.0, 1.0])
    turn = lambda goal: Rotation.from_matrix(goal @ now.T).magnitude()  # noqa: E731
    return flipped if turn(flipped) < turn(R) else R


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
            z = max(hi[2] - GRASP_DEPTH_M, lo[2] + 0.015)
            if size[2] > TALL_RATIO * min(size[0], size[1]):  # a bottle: as low on its neck as the palm lets
                z = hi[2] - TALL_GRASP_DEPTH_M
            point = np.array([centre[0], centre[1], z])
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


def _carry_height(b: LiberoBackend, scene: _Scene, held_name: str, goal: np.ndarray, held: np.ndarray,
                  floor: float = CARRY_Z_M) -> float:
    """The tool's height that keeps the held object's bottom CLEARANCE_M above everything its footprint
    (a disc of its half-width) passes over on the straight way from here to `goal`; at least `floor`."""
    start = b.eef()["pos"][:2] + held[:2]
    end = np.asarray(goal[:2]) + held[:2]
    lo_h, hi_h = scene.object_box(held_name)
    reach = float(np.max(hi_h[:2] - lo_h[:2])) / 2
    path = start + np.linspace(0.0, 1.0, 50)[:, None] * (end - start)
    top = -np.inf
    for name in (*scene.inner.objects_dict, *scene.inner.fixtures_dict):
        if name == held_name or name in TABLES:
            continue
        try:
            lo, hi = scene.object_box(name)
        except (ValueError, AttributeError):
            continue
        if np.min(np.linalg.norm(path - np.clip(path, lo[:2], hi[:2]), axis=1)) < reach:
            top = max(top, float(hi[2]))
    return max(floor, top + CLEARANCE_M - held[2])


def place(b: LiberoBackend, scene: _Scene, target: str, held: np.ndarray, held_name: str) -> None:
    """Release the held object (its bottom centre at `held` from the tool point) above the target."""
    if not DRAWER_REGION.search(target) and scene.tilted(target):
        return lean(b, scene, target, held, held_name)
    point, top = scene.target(target)
    if DRAWER_REGION.search(target):  # inside an open drawer: set it down on the region's floor
        top = scene.region_floor(target) + DRAWER_RELEASE_M - RELEASE_ABOVE_M
    place_at(b, scene, point, top, held, held_name)


def place_at(b: LiberoBackend, scene: _Scene, point: np.ndarray, top: float, held: np.ndarray,
             held_name: str, floor: float = CARRY_Z_M, retreat: float | None = None) -> None:
    """Release the held object's bottom centre RELEASE_ABOVE_M above (point's x, y, top), carried at
    `floor` or higher, and retreat up by `retreat` (to the carrying height if None)."""
    R = b.tool_rotation()
    tool = np.array([point[0] - held[0], point[1] - held[1], top + RELEASE_ABOVE_M - held[2]])
    carry = max(_carry_height(b, scene, held_name, tool, held, floor), tool[2])
    here = b.eef()["pos"]
    if carry > here[2] + 0.01:
        b.move([here[0], here[1], carry], R)
    b.move([tool[0], tool[1], carry], R)
    b.move(tool, R)
    b.grip(JAW_OPEN_M)
    b.move([tool[0], tool[1], carry if retreat is None else tool[2] + retreat], R)


def lean(b: LiberoBackend, scene: _Scene, target: str, held: np.ndarray, held_name: str) -> None:
    """Set the held object's bottom (its body origin, which LIBERO's predicate reads) LEAN_OUT_M out from a
    tilted region site along the normal its predicate uses, the object leaning LEAN_RAD towards the side
    the site faces (a bottle resting in a wine rack)."""
    site, normal = scene.site_frame(target)
    towards = np.array([normal[0], normal[1], 0.0])
    towards /= np.linalg.norm(towards)
    Q = Rotation.from_rotvec(np.cross([0.0, 0.0, 1.0], towards) * LEAN_RAD).as_matrix()
    R = b.tool_rotation()
    origin = b.object_pose(held_name)[0] - b.eef()["pos"]  # the body origin, from the tool point
    tool = site + LEAN_OUT_M * normal - Q @ origin
    approach = tool + [0.0, 0.0, APPROACH_M]  # set down from above, onto the rack's top shelf
    carry = max(_carry_height(b, scene, held_name, approach, held), approach[2])
    here = b.eef()["pos"]
    b.move([here[0], here[1], carry], R)
    b.move([approach[0], approach[1], carry], R)
    b.move([approach[0], approach[1], carry], Q @ R)  # turned up here, clear of the rack
    b.move(approach, Q @ R)
    b.move(tool, Q @ R)
    b.grip(JAW_OPEN_M)
    b.move(approach, Q @ R)
    b.move([approach[0], approach[1], carry], Q @ R)


def _crowded(scene: _Scene, name: str, point: np.ndarray, room: float = HAND_ROOM_M) -> bool:
    """Whether something other than `name` stands within `room` of this point (xy): no room for the hand."""
    for other in (*scene.inner.objects_dict, *scene.inner.fixtures_dict):
        if other == name or other in TABLES:
            continue
        try:
            lo, hi = scene.object_box(other)
        except (ValueError, AttributeError):
            continue
        if np.linalg.norm(point[:2] - np.clip(point[:2], lo[:2], hi[:2])) < room:
            return True
    return False


def push(b: LiberoBackend, scene: _Scene, name: str, region: str) -> None:
    """Slide an object along the table until its centre is in the region: pushed straight at the region's
    centre from behind by both open fingers, which straddle its centre line (the arm cannot reach far
    enough behind an object on the table's far side to push it back towards the robot)."""
    goal = scene.site(region)
    for _ in range(PUSH_TRIES):
        lo, hi = scene.object_box(name)
        centre = (lo + hi) / 2
        delta = goal[:2] - centre[:2]
        distance = float(np.linalg.norm(delta))
        if distance < PUSH_TOLERANCE_M:
            return
        way = np.array([delta[0], delta[1], 0.0]) / distance
        R = _yaw_down(math.atan2(way[1], way[0]) + math.pi / 2)  # the jaw (and so the fingers) across the push
        start = np.array([centre[0], centre[1], lo[2] + PUSH_HEIGHT_M])
        start -= way * (float(np.max(hi[:2] - lo[:2])) / 2 + PUSH_BEHIND_M)
        if _crowded(scene, name, start):  # the hand leans over the object: only the fingers need room
            axis = np.cross([0.0, 0.0, -1.0], -way)
            R = Rotation.from_rotvec(axis / np.linalg.norm(axis) * PUSH_LEAN_RAD).as_matrix() @ R
        end = start + way * distance
        b.grip(JAW_OPEN_M)
        tool = b.eef()["pos"]
        b.move([tool[0], tool[1], max(tool[2], CARRY_Z_M)], R)
        b.move([start[0], start[1], hi[2] + APPROACH_M], R)
        b.move(start, R)
        b.move(end, R)
        back = end - way * 0.02
        b.move(back, R)
        b.move([back[0], back[1], hi[2] + APPROACH_M], R)


def turn_on(b: LiberoBackend, scene: _Scene, name: str) -> None:
    """Grasp the knob's raised ridge from above, the jaw closing across it, and twist it by KNOB_TURN_RAD
    about its hinge (positive: LIBERO's "on" side)."""
    m, d = b.model, b.data
    joint = m.joint(scene.inner.get_object(name).joints[0])
    knob = int(joint.bodyid[0])
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == knob and m.geom_group[g] == 0]
    ridge = max(geoms, key=lambda g: d.geom_xpos[g][2] + m.geom_size[g].max())  # the highest: the handle
    R_ridge = b._to_base(np.zeros(3), d.geom_xmat[ridge].reshape(3, 3))[1]
    extents = np.abs(R_ridge) @ m.geom_size[ridge]  # its half-extents along the base's axes
    along = np.array([1.0, 0.0]) if extents[0] > extents[1] else np.array([0.0, 1.0])
    yaw = math.atan2(along[0], -along[1])  # the jaw closes across the ridge
    lo, hi = _box(b, {knob})
    axis = b._to_base(d.xanchor[joint.id].copy())[0]
    point = np.array([axis[0], axis[1], hi[2] - 0.015])
    b.grip(JAW_OPEN_M)
    tool = b.eef()["pos"]
    b.move([tool[0], tool[1], max(tool[2], CARRY_Z_M)], _yaw_down(yaw))
    b.move(point + [0.0, 0.0, APPROACH_M], _yaw_down(yaw))
    b.move(point, _yaw_down(yaw))
    b.grip(0.0)
    for fraction in np.linspace(0.25, 1.0, 4):
        b.move(point, _yaw_down(yaw + KNOB_TURN_RAD * fraction))
    b.grip(JAW_OPEN_M)
    b.move(point + [0.0, 0.0, APPROACH_M], b.tool_rotation())


def _drawer(b: LiberoBackend, scene: _Scene, region: str) -> tuple[int, int, np.ndarray]:
    """The drawer body `region` names (e.g. wooden_cabinet_1_middle_region), its joint, and the direction
    it opens in (base frame, horizontal)."""
    owner = next(o for o in scene.inner.fixtures_dict if region.startswith(o + "_"))
    level = region[len(owner) + 1:].removesuffix("_region")  # top, middle, bottom
    m = b.model
    drawer = next(i for i in range(m.nbody) if m.body(i).name == f"{owner}_cabinet_{level}")
    joint = m.body_jntadr[drawer]
    axis_world = b.data.xmat[drawer].reshape(3, 3) @ m.jnt_axis[joint]
    _, Rb = b._base()
    outward = -(Rb.T @ axis_world)  # the drawer opens towards negative joint travel
    outward[2] = 0.0
    return drawer, joint, outward / np.linalg.norm(outward)


def _drawer_open(b: LiberoBackend, scene: _Scene, region: str) -> bool:
    _, joint, _ = _drawer(b, scene, region)
    return bool(b.data.qpos[b.model.jnt_qposadr[joint]] < LIBERO_OPEN_BELOW)


def _sweep(b: LiberoBackend, scene: _Scene, region: str) -> tuple[np.ndarray, np.ndarray]:
    """The box (base frame) the drawer passes through when it opens: where the arm cannot reach under it."""
    drawer, _, outward = _drawer(b, scene, region)
    lo, hi = _box(b, _subtree(b.model, drawer))
    shift = outward * HANDLE_PULL_M
    return np.minimum(lo, lo + shift), np.maximum(hi, hi + shift)


def _free_spot(b: LiberoBackend, scene: _Scene, name: str, avoid: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The table spot nearest the object where its footprint overlaps no other object or fixture and
    stays out of `avoid`'s footprint, within the arm's comfortable reach."""
    lo, hi = scene.object_box(name)
    centre, radius = (lo + hi)[:2] / 2, float(np.max(hi - lo)) / 2 + SPOT_MARGIN_M  # its footprint: a disc
    boxes = [avoid]
    for other in (*scene.inner.objects_dict, *scene.inner.fixtures_dict):
        if other != name and other not in TABLES:
            try:
                boxes.append(scene.object_box(other))
            except (ValueError, AttributeError):
                continue
    steps = np.arange(-0.25, 0.2501, 0.01)
    offsets = sorted(((dx, dy) for dx in steps for dy in steps), key=lambda o: math.hypot(*o))
    for dx, dy in offsets:
        spot = centre + (dx, dy)
        if not REACH_M[0] < np.linalg.norm(spot) < REACH_M[1]:
            continue
        if all(np.linalg.norm(spot - np.clip(spot, box_lo[:2], box_hi[:2])) > radius for box_lo, box_hi in boxes):
            return spot
    raise _Failed(f"no free spot for {name}")


def clear_drawer(b: LiberoBackend, scene: _Scene, region: str, name: str) -> None:
    """If the object stands where the shut drawer would open over it (the arm could not reach it under
    the open drawer), set it down on a free spot first."""
    if _drawer_open(b, scene, region):
        return
    sweep = _sweep(b, scene, region)
    lo, hi = scene.object_box(name)
    if np.any(hi[:2] <= sweep[0][:2]) or np.any(lo[:2] >= sweep[1][:2]):
        return
    spot = _free_spot(b, scene, name, sweep)
    held = pick(b, scene, name)
    place_at(b, scene, np.array([spot[0], spot[1], lo[2]]), float(lo[2]), held, name, floor=-np.inf, retreat=APPROACH_M)


def open_drawer(b: LiberoBackend, scene: _Scene, region: str) -> None:
    """Pinch the handle of the drawer `region` names (e.g. wooden_cabinet_1_middle_region) and pull."""
    if _drawer_open(b, scene, region):
        return
    drawer, _, outward = _drawer(b, scene, region)
    m = b.model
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
    R = _jaw_flip_nearest(R, b.tool_rotation())
    b.move([tool[0], tool[1], max(tool[2], handle[2] + 0.1)], R)
    b.move(handle + outward * APPROACH_M + [0.0, 0.0, 0.0], R)
    b.move(handle + outward * 0.005, R)
    b.grip(0.0)
    for fraction in np.linspace(0.25, 1.0, 4):
        b.move(handle + outward * (0.005 + HANDLE_PULL_M * fraction), R)
    b.grip(JAW_OPEN_M)
    b.move(b.eef()["pos"] + outward * 0.08, R)


def script(goal_state: list) -> list[tuple]:
    """The motions that reach a BDDL goal (its parsed_problem["goal_state"]), e.g. [("pick", obj),
    ("place", target, obj)]; ValueError for a goal no motion here reaches."""
    steps: list[tuple] = []
    for state in goal_state:
        predicate = state[0].lower()
        if predicate in ("on", "in") and len(state) == 3:
            obj, target = state[1], state[2]
            if predicate == "on" and TABLE_REGION.match(target):
                steps.append(("push", obj, target))
                continue
            if predicate == "in" and DRAWER_REGION.search(target):
                steps += [("clear_drawer", target, obj), ("open_drawer", target)]
            steps += [("pick", obj), ("place", target, obj)]
        elif predicate == "open" and len(state) == 2:
            steps.append(("open_drawer", state[1]))
        elif predicate == "turnon" and len(state) == 2:
            steps.append(("turn_on", state[1]))
        else:
            raise ValueError(f"no scripted demonstrator for the goal {state}")
    return steps


MOTIONS = {"push": push, "open_drawer": open_drawer, "clear_drawer": clear_drawer, "turn_on": turn_on}


def run_goal(b: LiberoBackend) -> None:
    scene = _Scene(b)
    held = None
    for motion, *args in script(scene.inner.parsed_problem["goal_state"]):
        if motion == "pick":
            held = pick(b, scene, *args)
        elif motion == "place":
            place(b, scene, args[0], held, args[1])
        else:
            MOTIONS[motion](b, scene, *args)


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
