"""The robosuite backend on its own: motion, jaw, frames, layouts and camera geometry, against real MuJoCo."""

import worker  # noqa: F401  (headless rendering is chosen before mujoco is imported)
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from worker.backends import make_backend
from worker.backends.robosuite import CAMERAS, LAYOUT_SHIFTS_M, RobosuiteBackend

LIFT_CAMERAS = ["agentview", "frontview", "birdview", "robot0_eye_in_hand"]


@pytest.fixture(scope="module")
def lift():
    b = RobosuiteBackend("Lift", 7, horizon=2000, cameras=LIFT_CAMERAS, scene={})
    yield b
    b.close()


def _angle(Ra, Rb):
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra @ Rb.T) - 1) / 2, -1, 1))))


def _world_from_base(b):
    body = b.data.body("robot0_base")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = body.xmat.reshape(3, 3), body.xpos
    return T


def _base_pos(b, world_xyz):
    return (np.linalg.inv(_world_from_base(b)) @ np.append(world_xyz, 1.0))[:3]


def test_move_reaches_the_target_and_reports_the_residual(lift):
    start, steps = lift.eef()["pos"], lift.steps
    target = start + np.array([0.08, 0.05, -0.06])
    residual = lift.move(list(target))
    assert residual < 0.004
    assert residual == pytest.approx(np.linalg.norm(target - lift.eef()["pos"]))
    assert lift.steps - steps < 60


def test_move_turns_the_tool_and_keeps_it_turned(lift):
    R = Rotation.from_euler("z", 40, degrees=True).as_matrix() @ lift.tool_rotation()
    pos = lift.eef()["pos"]
    assert lift.move(pos, R) < 0.004
    assert _angle(lift.tool_rotation(), R) < 1.5
    lift.move(pos + [0.0, 0.0, 0.05])  # R=None keeps the orientation
    assert _angle(lift.tool_rotation(), R) < 1.5
    quat = lift.eef()["quat"]  # wxyz of the same frame
    assert _angle(Rotation.from_quat(np.roll(quat, -1)).as_matrix(), lift.tool_rotation()) < 1e-3


def test_an_unreachable_target_stops_early_with_its_residual(lift):
    start, steps = lift.eef()["pos"], lift.steps
    residual = lift.move([0.5, 0.0, -0.3])  # under the table top (base frame: the table is at z = -0.11)
    assert residual > 0.1 and lift.steps - steps < 60
    assert lift.move(start) < 0.004  # and the arm comes back from the table


def test_the_jaw_opens_and_closes(lift):
    assert lift.grip(0.08) == pytest.approx(0.078, abs=0.003)
    assert lift.gripper()["effort"] < 0.1
    assert lift.grip(0.0) < 0.004  # nothing between the fingers
    assert lift.gripper()["effort"] < 0.2
    assert lift.grip(0.04) == pytest.approx(0.04, abs=0.003)


@pytest.mark.parametrize("cam", ["agentview", "frontview", "birdview", "robot0_eye_in_hand"])
def test_deprojected_pixels_match_mujoco_rays(lift, cam):
    frame = lift.capture(cam)
    assert frame["rgb"].shape == (256, 256, 3) and frame["depth"].shape == (256, 256)
    K, T = frame["K"], _world_from_base(lift) @ frame["T_base_cam"]  # camera pose in the world, for mj_ray
    errors = []
    for u, v in [(40, 60), (128, 128), (200, 90), (90, 210), (230, 230), (128, 240)]:
        z = float(frame["depth"][v, u])
        point = T @ np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z, 1.0])
        direction = T[:3, :3] @ np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0])
        direction /= np.linalg.norm(direction)
        geom = np.zeros(1, np.int32)
        # robosuite's visual geoms are group 1 (what the backend renders); 0 is collision, 2 markers
        distance = mujoco.mj_ray(lift.model, lift.data, T[:3, 3], direction,
                                 np.array([0, 1, 0, 0, 0, 0], np.uint8), 1, -1, geom)
        if distance < 0:
            continue
        errors.append(np.linalg.norm(point[:3] - (T[:3, 3] + distance * direction)))
    assert len(errors) >= 3
    assert max(errors) < 0.002


def test_segmentation_names_the_cube(lift):
    frame = lift.capture("agentview")
    names = set().union(*frame["labels"].values())
    assert "body:cube_main" in names
    assert not any(name.endswith("_collision") for name in names)  # visual geoms only
    assert not any(name.startswith("site:") for name in names)  # robosuite's sites are markers


def test_act_takes_the_envs_own_action_vector(lift):
    with pytest.raises(ValueError, match="7 numbers"):
        lift.act([0.0] * 6)
    pos, R, steps = lift.eef()["pos"], lift.tool_rotation(), lift.steps
    lift.act(list(pos) + list(Rotation.from_matrix(R).as_rotvec()) + [0.0])  # hold still, in the base frame
    assert lift.steps == steps + 1
    assert np.linalg.norm(lift.eef()["pos"] - pos) < 0.002


def test_unknown_cameras_arms_and_overrides_are_refused(lift):
    with pytest.raises(ValueError, match="unknown camera"):
        lift.capture("sideview")  # the model has it, this task was not given it
    for arm in ("left", 1, "robot1"):
        with pytest.raises(ValueError, match="unknown arm"):
            lift.eef(arm)
    with pytest.raises(ValueError, match="unknown arm"):
        lift.move(lift.eef()["pos"], arm="left")
    assert lift.arms == ("right",) and lift.eef(0)["pos"] == pytest.approx(lift.eef("right")["pos"])
    with pytest.raises(ValueError, match="unknown robosuite scene overrides"):
        RobosuiteBackend("Lift", 0, horizon=100, cameras=[], scene={"lighting": "dim"})
    with pytest.raises(ValueError, match="unknown layout"):
        RobosuiteBackend("Lift", 0, horizon=100, cameras=[], scene={"layout": "rot"})
    with pytest.raises(ValueError, match="unknown robosuite task"):
        RobosuiteBackend("Juggle", 0, horizon=100, cameras=[], scene={})
    with pytest.raises(ValueError, match="has no camera"):
        RobosuiteBackend("PickPlaceCan", 0, horizon=100, cameras=["sideview"], scene={})


def test_the_same_seed_gives_the_same_layout_and_another_seed_another():
    layouts = []
    for seed, scene in ((5, {}), (5, {}), (6, {}), (5, {"layout": "pos"})):
        b = make_backend("robosuite", "Lift", seed, horizon=100, cameras=[], scene=scene)
        layouts.append((b.data.body("cube_main").xpos.copy(), b.data.qpos.copy()))
        assert b.versions()["robosuite"] == "1.5.2"
        b.close()
    (cube, qpos), (cube_again, qpos_again), (other, _), (shifted, _) = layouts
    assert np.array_equal(cube, cube_again) and np.array_equal(qpos, qpos_again)
    assert not np.allclose(cube, other)
    # the same draws, from ranges shifted out of the default +-3 cm around the table centre
    assert shifted[:2] - cube[:2] == pytest.approx(LAYOUT_SHIFTS_M["Lift"], abs=1e-9)
    assert min(abs(shifted[0]), abs(shifted[1])) > 0.03


@pytest.mark.parametrize("task, kind, name, approach", [
    ("Stack", "body", "cubeA_main", [0, 0, 0.08]),
    ("PickPlaceCan", "body", "Can_main", [0, 0, 0.1]),
    ("NutAssemblyRound", "geom", "RoundNut_g8", [0, 0, 0.08]),  # the nut's handle
    ("Door", "geom", "Door_handle", [0, 0.1, 0.03]),  # in front of the handle bar
])
def test_each_task_builds_with_the_pos_layout_and_its_object_is_in_reach(task, kind, name, approach):
    b = RobosuiteBackend(task, 3, horizon=200, cameras=CAMERAS[task], scene={"layout": "pos"})
    try:
        assert b.arms == ("right",) and b.action_dim == 7
        world = b.data.body(name).xpos if kind == "body" else b.data.geom(name).xpos
        assert b.move(_base_pos(b, world) + approach) < 0.004
        assert not b.succeeded
    finally:
        b.close()


def test_two_arm_handover_addresses_both_arms_and_holds_the_idle_one():
    b = RobosuiteBackend("TwoArmHandover", 0, horizon=500, cameras=["agentview", "robot1_eye_in_hand"], scene={})
    try:
        assert b.arms == ("robot0", "robot1") and b.action_dim == 14
        p0, p1 = b.eef("robot0")["pos"], b.eef(1)["pos"]
        assert p1 == pytest.approx(b.eef("robot1")["pos"])
        assert p1[1] - p0[1] == pytest.approx(1.2, abs=0.05)  # robot1's hand, in robot0's base frame
        with pytest.raises(ValueError, match="unknown arm"):
            b.eef(2)
        target1 = p1 + [0.05, -0.05, 0.05]
        assert b.move(target1, arm="robot1") < 0.004
        assert np.linalg.norm(b.eef(0)["pos"] - p0) < 0.001
        assert b.move(p0 + [0.1, 0.1, 0.0], arm=0) < 0.004
        assert np.linalg.norm(b.eef(1)["pos"] - target1) < 0.004
        width0 = b.gripper(0)["width"]
        assert b.grip(0.0, arm="robot1") < 0.004
        assert b.gripper(0)["width"] == pytest.approx(width0, abs=0.001)
        with pytest.raises(ValueError, match="14 numbers"):
            b.act([0.0] * 7)
    finally:
        b.close()


def test_a_scripted_pick_lifts_the_cube_and_success_is_latched_without_ending_the_episode():
    b = RobosuiteBackend("Lift", 2, horizon=300, cameras=[], scene={})
    try:
        cube = _base_pos(b, b.data.body("cube_main").xpos)  # what the oracle perception would report
        b.grip(0.08)
        b.move(cube + [0, 0, 0.08])
        b.move(cube)
        assert b.grip(0.0) > 0.03  # closed on the cube, not on air
        assert b.gripper()["effort"] > 0.5
        b.move(cube + [0, 0, 0.15])  # the predicate holds during this move: nothing tells the program
        assert b.succeeded
        assert b.data.body("cube_main").xpos[2] > 0.84
        b.move(cube + [0, 0, 0.05])  # the episode goes on, and success stays latched
        assert b.succeeded
    finally:
        b.close()
