"""Every number in a pack is in the API's terms, whoever wrote the file: one recorded demonstration per
backend, rewritten by a test helper as each producer the reader accepts writes it (ours; robomimic's
layout: world-frame positions, the hand body's (x, y, z, w) quaternion, upright images, OSC_POSE delta
actions; robosuite's collection tools: states and actions only), is distilled, and then

- an episode reset to the same state reports, through eef() and gripper(), what the pack says
  (within 1 mm and 1 degree) at every keyframe;
- the pack's keyframe image is the camera's image as capture() returns it (not upside down), and the
  pixel where the pack's tool point projects deprojects onto the hand;
- the pack's actions, sent through act() from the demonstration's first state, reproduce the
  demonstrated path (REPLAY_TOLERANCE_M).
LIBERO's layout is checked in tests/test_libero.py (it needs the LIBERO environment).
"""

from __future__ import annotations

import io
import json
import shutil

import cv2
import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from server.catalog.builtin import task_by_id
from worker.demos.record import record
from worker.distill.pack import build
from worker.distill.reader import read
from worker.distill.render import StateRenderer, needs_replay
from worker.perception import deproject

POSITION_TOLERANCE_M = 0.001
ANGLE_TOLERANCE_DEG = 1.0
# Replayed through act(), the arm follows the same commands from the same state; what differs is the
# jaw (robosuite ramps it by the command's sign where the demonstrator set its target at once), and so
# how the fingers meet the object.
REPLAY_TOLERANCE_M = 0.005
HAND_DEPROJECTION_M = 0.06  # the visible hand surface around the tool point (fingers 5 cm long)
IMAGE_SIZE = 64
FIXTURE_DELTA_SCALE = (0.2, 1.0)  # metres and radians per unit of the robomimic-layout copy's delta actions


def angle_deg(q1, q2) -> float:
    dot = abs(float(np.dot(q1, q2)) / (np.linalg.norm(q1) * np.linalg.norm(q2)))
    return float(np.degrees(2 * np.arccos(min(dot, 1.0))))


def pack_of(path, backend: str, env_name: str):
    demo_file = read(path, backend=backend)
    demo = demo_file.demos[0]
    renderer = StateRenderer(backend, env_name, size=IMAGE_SIZE) if needs_replay(demo) else None
    try:
        return demo_file, build(demo_file, demo, intent="x", renderer=renderer)
    finally:
        if renderer is not None:
            renderer.close()


def keyframe_errors(backend, pack, states, model_file) -> dict:
    """Each keyframe's state loaded into the backend: how far eef() and gripper() are from the pack."""
    body = json.loads(pack.files["pack.json"])
    errors = {"pos_mm": 0.0, "angle_deg": 0.0, "width_mm": 0.0}
    for keyframe in body["keyframes"]:
        backend.load_state(states[keyframe["t"]], model_file)
        for index, (arm, state) in enumerate(sorted(keyframe["state"].items())):
            eef = backend.eef(index)
            errors["pos_mm"] = max(errors["pos_mm"], 1000 * float(np.abs(eef["pos"] - state["eef_pos"]).max()))
            errors["angle_deg"] = max(errors["angle_deg"], angle_deg(eef["quat"], state["eef_quat"]))
            errors["width_mm"] = max(errors["width_mm"],
                                     1000 * abs(backend.gripper(index)["width"] - state["gripper_width"]))
    return errors


def image_and_pixel_check(backend, pack, states, model_file, cam: str) -> dict:
    """At the keyframe where the jaw first closes (or a middle one): the pack's view against capture() (resized to the pack's
    size), upright and flipped; and the deprojection of the pixel where the pack's tool point projects."""
    body = json.loads(pack.files["pack.json"])
    keyframe = next((k for k in body["keyframes"] if "gripper" in k["selected_by"]),
                    body["keyframes"][len(body["keyframes"]) // 2])
    backend.load_state(states[keyframe["t"]], model_file)
    frame = backend.capture(cam)
    stored = cv2.imdecode(np.frombuffer(pack.files[keyframe["views"][cam]], np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    live = cv2.resize(frame["rgb"], stored.shape[:2][::-1], interpolation=cv2.INTER_AREA)
    upright = float(np.abs(stored.astype(float) - live).mean())
    flipped = float(np.abs(stored[::-1].astype(float) - live).mean())
    tool = np.asarray(keyframe["state"]["robot0"]["eef_pos"])
    in_camera = np.linalg.inv(frame["T_base_cam"]) @ np.append(tool, 1.0)
    u, v = (frame["K"] @ in_camera[:3])[:2] / in_camera[2]
    point = deproject(frame, u, v)
    return {"upright": upright, "flipped": flipped, "deprojected_m": float(np.linalg.norm(point - tool))}


def assert_in_the_apis_terms(errors: dict, views: dict) -> None:
    """The pack's keyframe states within 1 mm / 1 degree of the API's, its images upright, its tool point on the hand."""
    assert errors["pos_mm"] < 1000 * POSITION_TOLERANCE_M and errors["width_mm"] < 1000 * POSITION_TOLERANCE_M
    assert errors["angle_deg"] < ANGLE_TOLERANCE_DEG
    assert views["upright"] < views["flipped"] / 2, views
    assert views["deprojected_m"] < HAND_DEPROJECTION_M, views


def replay_error(backend, pack) -> tuple[float, float]:
    """(error at the first state, largest error along the path), in metres: the pack's actions sent
    through act() from the reset episode, against the pack's state path."""
    path = json.loads(pack.files["state_path.json"])
    actions = np.load(io.BytesIO(pack.files["actions.npy"]))
    eef = np.array(path["arms"]["robot0"]["eef_pos"])
    reached = {0: backend.eef(0)["pos"]}
    for t, row in enumerate(actions[:-1], start=1):
        backend.act(row.tolist())
        reached[t] = backend.eef(0)["pos"]
    errors = [float(np.linalg.norm(reached[t] - eef[i])) for i, t in enumerate(path["t"])]
    return errors[0], max(errors)


# --- the producers' layouts, written from one of our recordings ------------------------------------
def robomimic_layout(source, target, env_name: str) -> None:
    """As robomimic's dataset_states_to_obs writes a robosuite file: robosuite's own observations of each
    state (world frame; robot0_eef_quat is the hand body's (x, y, z, w)), upright images, and OSC_POSE
    delta actions in robosuite 1.4's flat controller form (world-frame deltas)."""
    from worker.backends.robosuite import RobosuiteBackend

    pos_scale, rot_scale = FIXTURE_DELTA_SCALE
    with h5py.File(source, "r") as ours, h5py.File(target, "w") as theirs:
        src = ours["data/demo_0"]
        states, model_file = src["states"][()], src.attrs["model_file"]
        backend = RobosuiteBackend(env_name, 0, horizon=10, cameras=[], scene={})
        observed = []
        try:
            for state in states:
                backend.load_state(state, model_file)
                observed.append(backend.env._get_observations(force_update=True))
        finally:
            backend.close()
        pick = lambda key: np.stack([o[key] for o in observed])  # noqa: E731
        site_world = Rotation.from_quat(pick("robot0_eef_quat_site")).as_matrix()
        absolute = src["actions"][()]  # ours: absolute world-frame poses
        deltas = np.concatenate([
            (absolute[:, :3] - pick("robot0_eef_pos")) / pos_scale,
            Rotation.from_matrix(Rotation.from_rotvec(absolute[:, 3:6]).as_matrix()
                                 @ np.transpose(site_world, (0, 2, 1))).as_rotvec() / rot_scale,
            absolute[:, 6:]], axis=1)
        assert np.abs(deltas[:, :6]).max() <= 1.0  # within the declared input range: nothing clipped
        data = theirs.create_group("data")
        controller = {"type": "OSC_POSE", "control_delta": True, "input_max": 1, "input_min": -1,
                      "output_max": [pos_scale] * 3 + [rot_scale] * 3,
                      "output_min": [-pos_scale] * 3 + [-rot_scale] * 3, "kp": 150}
        data.attrs["env_args"] = json.dumps({"env_name": env_name, "type": 1, "env_kwargs": {
            "control_freq": 20, "controller_configs": controller}})
        data.attrs["total"] = len(states)
        group = data.create_group("demo_0")
        group.attrs["model_file"], group.attrs["num_samples"] = model_file, len(states)
        group.create_dataset("states", data=states)
        group.create_dataset("actions", data=deltas)
        for name in ("rewards", "dones"):
            group.create_dataset(name, data=src[name][()])
        for key in ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "robot0_joint_pos", "cube_pos"):
            group.create_dataset(f"obs/{key}", data=pick(key))
        for name in [n for n in src["obs"] if n.endswith("_image")]:
            group.create_dataset(f"obs/{name}", data=src["obs"][name][()][:, ::-1])  # robomimic's are upright


def tools_layout(source, target, env_name: str, controller: dict | None) -> None:
    """As robosuite's gather_demonstrations_as_hdf5 writes it: env, env_info (with the controller the
    collection script made its env with), and per demo (from demo_1) the MJCF, states and actions."""
    with h5py.File(source, "r") as ours, h5py.File(target, "w") as theirs:
        data = theirs.create_group("data")
        data.attrs["env"] = env_name
        data.attrs["env_info"] = json.dumps({"env_name": env_name, "robots": ["Panda"],
                                             **({"controller_configs": controller} if controller else {})})
        src = ours["data/demo_0"]
        group = data.create_group("demo_1")
        group.attrs["model_file"] = src.attrs["model_file"]
        group.create_dataset("states", data=src["states"][()])
        group.create_dataset("actions", data=src["actions"][()])


ROBOSUITE_ABSOLUTE = {"type": "BASIC", "body_parts": {"right": {
    "type": "OSC_POSE", "input_type": "absolute", "input_ref_frame": "world", "kp": 150}}}


# --- robosuite -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lift(tmp_path_factory):
    folder = tmp_path_factory.mktemp("consistency")
    ours = folder / "ours.hdf5"
    task = task_by_id("rs.lift")
    (episode,) = record(task, 1, ours, backend="robosuite", image_size=IMAGE_SIZE)
    files = {"ours": ours, "robomimic": folder / "robomimic.hdf5", "robosuite-tools": folder / "tools.hdf5"}
    robomimic_layout(ours, files["robomimic"], task.env_name)
    tools_layout(ours, files["robosuite-tools"], task.env_name, ROBOSUITE_ABSOLUTE)
    return {"files": files, "seed": episode.seed, "task": task}


MEASURED: dict[str, dict] = {}


@pytest.mark.parametrize("producer", ["ours", "robomimic", "robosuite-tools"])
def test_a_robosuite_pack_is_in_the_apis_terms(lift, producer):
    from worker.backends.robosuite import RobosuiteBackend

    task, path = lift["task"], lift["files"][producer]
    demo_file, pack = pack_of(path, "robosuite", task.env_name)
    assert demo_file.producer.name == producer.replace("ours", "encore")
    demo = demo_file.demos[0]
    backend = RobosuiteBackend(task.env_name, lift["seed"], horizon=demo.length + 5, cameras=["agentview"], scene={})
    try:
        errors = keyframe_errors(backend, pack, demo.states, demo.model_file)
        views = image_and_pixel_check(backend, pack, demo.states, demo.model_file, "agentview")
    finally:
        backend.close()
    replay = RobosuiteBackend(task.env_name, lift["seed"], horizon=demo.length + 5, cameras=[], scene={})
    try:
        start, along = replay_error(replay, pack)
    finally:
        replay.close()
    MEASURED[producer] = {**errors, **views, "replay_start_mm": 1000 * start, "replay_path_mm": 1000 * along}
    print(producer, {k: round(v, 4) for k, v in MEASURED[producer].items()})
    assert_in_the_apis_terms(errors, views)
    assert start < POSITION_TOLERANCE_M  # the reset episode starts where the demonstration did
    assert along < REPLAY_TOLERANCE_M
    described = json.loads(pack.files["pack.json"])["actions"]
    assert described["components"][0].startswith("robot0 x: tool position, metres, absolute, robot0 base frame")


def test_a_file_whose_controller_is_not_declared_keeps_no_actions(lift, tmp_path):
    path = tmp_path / "tools_without_controller.hdf5"
    tools_layout(lift["files"]["ours"], path, lift["task"].env_name, None)
    _, pack = pack_of(path, "robosuite", lift["task"].env_name)
    assert "actions.npy" not in pack.files
    assert "does not say which controller" in json.loads(pack.files["pack.json"])["actions"]["omitted"]


def test_images_of_unknown_orientation_are_refused(lift, tmp_path):
    from worker.distill.reader import DemoFileError

    path = tmp_path / "unknown.hdf5"
    shutil.copy(lift["files"]["robomimic"], path)
    with h5py.File(path, "a") as f:
        f["data"].attrs["macros_image_convention"] = "sideways"
    with pytest.raises(DemoFileError, match="cannot tell whether obs/agentview_image is stored upright"):
        read(path)


# --- Meta-World ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def door(tmp_path_factory):
    folder = tmp_path_factory.mktemp("consistency_mw")
    task = task_by_id("mw.door-open")
    ours = folder / "ours.hdf5"
    (episode,) = record(task, 1, ours, backend="metaworld", image_size=IMAGE_SIZE)
    tools = folder / "tools.hdf5"
    tools_layout(ours, tools, task.env_name, None)
    return {"files": {"ours": ours, "robosuite-tools": tools}, "seed": episode.seed, "task": task}


@pytest.mark.parametrize("producer", ["ours", "robosuite-tools"])
def test_a_metaworld_pack_is_in_the_apis_terms(door, producer):
    from worker.backends.metaworld import MetaWorldBackend

    task = door["task"]
    demo_file, pack = pack_of(door["files"][producer], "metaworld", task.env_name)
    demo = demo_file.demos[0]
    backend = MetaWorldBackend(task.env_name, door["seed"], horizon=demo.length + 5, cameras=["corner"], scene={})
    try:
        errors = keyframe_errors(backend, pack, demo.states, demo.model_file)
        views = image_and_pixel_check(backend, pack, demo.states, demo.model_file, "corner")
    finally:
        backend.close()
    replay = MetaWorldBackend(task.env_name, door["seed"], horizon=demo.length + 5, cameras=[], scene={})
    try:
        start, along = replay_error(replay, pack)
    finally:
        replay.close()
    print(producer, {**errors, **views, "replay_start_mm": 1000 * start, "replay_path_mm": 1000 * along})
    assert_in_the_apis_terms(errors, views)
    assert start < POSITION_TOLERANCE_M and along < REPLAY_TOLERANCE_M


def test_packs_build_refuses_a_file_recorded_for_another_task(lift):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "server.cli.main", "packs", "build", str(lift["files"]["ours"]),
                           "--task", "mw.pick-place", "--json"], capture_output=True, text=True, timeout=300)
    assert done.returncode != 0 and not done.stdout
    assert "recorded on robosuite, but the task runs on metaworld" in done.stderr
    from worker.ingest import Refused, read_for_task  # the check itself, as the upload's job makes it

    with pytest.raises(Refused, match="records environment 'Lift', but the task is 'Stack'"):
        read_for_task(lift["files"]["robomimic"], "robosuite", "Stack")


@pytest.mark.slow
def test_both_arms_of_the_handover_replay_through_act(tmp_path):
    """TwoArmHandover: both arms' recorded world-frame commands, as act() poses in robot0's base frame
    (robot1's too), drive both hands along their demonstrated paths."""
    from worker.backends.robosuite import RobosuiteBackend
    from worker.demos import hdf5
    from worker.demos.record import DEMO_SEEDS_FROM
    from worker.demos.robosuite_scripted import demonstrate

    task = task_by_id("rs.two-arm-handover")
    episode = demonstrate(task.env_name, DEMO_SEEDS_FROM, cameras=[], max_steps=task.horizon)
    assert episode.success
    path = tmp_path / "handover.hdf5"
    hdf5.write(path, backend="robosuite", env_name=task.env_name, env_kwargs={}, instruction="x", episodes=[episode])
    demo_file = read(path)
    demo = demo_file.demos[0]
    renderer = StateRenderer("robosuite", task.env_name, cameras=["robot0_eye_in_hand"], size=32)
    try:
        pack = build(demo_file, demo, intent="x", renderer=renderer)
    finally:
        renderer.close()
    actions = np.load(io.BytesIO(pack.files["actions.npy"]))
    assert actions.shape[1] == 14
    state_path = json.loads(pack.files["state_path.json"])
    backend = RobosuiteBackend(task.env_name, DEMO_SEEDS_FROM, horizon=demo.length + 5, cameras=[], scene={})
    try:
        reached = [[backend.eef(i)["pos"] for i in range(2)]]
        for row in actions[:-1]:
            backend.act(row.tolist())
            reached.append([backend.eef(i)["pos"] for i in range(2)])
    finally:
        backend.close()
    reached = np.array(reached)[state_path["t"]]
    for i, arm in enumerate(("robot0", "robot1")):
        error = np.linalg.norm(reached[:, i] - np.array(state_path["arms"][arm]["eef_pos"]), axis=1).max()
        print(f"handover {arm} replay path error: {1000 * error:.3f} mm")
        assert error < REPLAY_TOLERANCE_M
