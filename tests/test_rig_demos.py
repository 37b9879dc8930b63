"""Demonstrations recorded on the rig (worker/rig/record.py): leader-follower teleoperation through Trossen's
driver, here with a scripted leader (and once with driver-backed leaders, their controllers simulated too)
and the followers' real drivers against trossen-arm-sim controllers, the cameras the simulated source. The file is in the robomimic/LIBERO layout with the API's own numbers;
uploaded like any other, a worker without the rig distils it into the k3 cells' packs; a file the
distiller cannot use is refused with the reason. Skipped, saying why, where the simulated controllers
cannot start."""

from __future__ import annotations

import io
import json
import time

import cv2
import h5py
import numpy as np
import pytest

pytest.importorskip("trossen_arm", reason="the rig extra is not installed (pip install -e '.[rig]')")

from server.catalog.builtin import task_by_id  # noqa: E402
from tests.conftest import auth  # noqa: E402
from tests.test_pack_consistency import ANGLE_TOLERANCE_DEG, POSITION_TOLERANCE_M, angle_deg  # noqa: E402
from tests.test_packs_api import upload  # noqa: E402
from worker.backends import descriptor  # noqa: E402
from worker.backends.rig import RigBackend  # noqa: E402
from worker.rig import config as rig_config  # noqa: E402
from worker.rig.leaders import scripted  # noqa: E402
from worker.rig.record import record  # noqa: E402
from worker.rig.simulator import SimulatedRig, SimulatorUnavailable  # noqa: E402

# Controllers of this module's own (the other rig tests' are on 127.0.0.2 and .3), so that it can run beside them.
HOSTS = ("127.0.0.4", "127.0.0.5")
LEADER_HOSTS = ("127.0.0.6", "127.0.0.7")  # simulated leader arms' controllers
IMAGE_SIZE = 48
CAMERAS = ["cam_high", "cam_front", "cam_left", "cam_right"]
TASK = "rig.cube-handover"
CELL = "rig.cube-handover.stock.k3"
SEGMENT_S = 0.3  # per waypoint of the scripted handover: about 3 s, 60 steps
JOINT_TOLERANCE_RAD = 0.005  # how close the followers come back to a recorded pose (the wrist settles within 3 mrad)
API = "/api/v1"


@pytest.fixture(scope="module")
def rig_file(tmp_path_factory):
    """The simulated rig's calibration file, with small images."""
    try:
        started = SimulatedRig(tmp_path_factory.mktemp("rig"), hosts=HOSTS).start()
    except SimulatorUnavailable as exc:
        pytest.skip(f"the simulated WidowX AI controllers cannot start here: {exc}")
    document = json.loads(started.config_path.read_text())
    document["scene"]["size"] = IMAGE_SIZE
    small = started.directory / "small.json"
    small.write_text(json.dumps(document))
    yield small
    started.stop()


@pytest.fixture(scope="module")
def rig(rig_file):
    return rig_config.load(rig_file)


@pytest.fixture(scope="module")
def recorded(rig, tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "handover.hdf5"
    task = task_by_id(TASK)
    (episode,) = record(rig, task.env_name, task.intent, [scripted(task.env_name, SEGMENT_S)], path, approach_s=1.5)
    return path, episode


@pytest.fixture(scope="module")
def cup_recorded(rig, tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "cup.hdf5"
    task = task_by_id("rig.cup-inversion")
    record(rig, task.env_name, task.intent, [scripted(task.env_name, SEGMENT_S)], path, approach_s=1.5)
    return path


def test_the_recording_is_in_the_robomimic_layout_with_every_camera(recorded):
    path, episode = recorded
    with h5py.File(path, "r") as f:
        data = f["data"]
        env_args, problem = json.loads(data.attrs["env_args"]), json.loads(data.attrs["problem_info"])
        assert env_args["type"] == 110 and env_args["env_name"] == "cube_handover"
        assert env_args["env_kwargs"]["control_freq"] == pytest.approx(20.0)
        assert problem["backend"] == "rig" and problem["recorder"] == "encore-rig"
        assert data.attrs["macros_image_convention"] == "opencv"
        demo = data["demo_0"]
        steps = len(demo["actions"])
        assert 50 <= steps <= 70 and demo["actions"].shape == (steps, 14) and "states" not in demo
        obs = demo["obs"]
        for i in range(2):
            assert obs[f"robot{i}_eef_pos"].shape == (steps, 3) and obs[f"robot{i}_eef_quat"].shape == (steps, 4)
            assert obs[f"robot{i}_joint_pos"].shape == (steps, 6) and obs[f"robot{i}_gripper_qpos"].shape == (steps, 2)
        for cam in CAMERAS:
            assert obs[f"{cam}_image"].shape == (steps, IMAGE_SIZE, IMAGE_SIZE, 3) and obs[f"{cam}_image"].dtype == np.uint8
            assert obs[f"{cam}_depth"].shape == (steps, IMAGE_SIZE, IMAGE_SIZE)
        cameras = json.loads(demo.attrs["cameras"])
        assert set(cameras) == set(CAMERAS) and np.asarray(cameras["cam_high"]["K"]).shape == (3, 3)
        actions, joints = demo["actions"][()], obs["robot1_joint_pos"][()]
        robot1_y = obs["robot1_eef_pos"][:, 1]
    # The followers followed: a step's joint command is where the arm is a few steps later (three on a quiet
    # machine; the simulated rig runs in real time, so a busy one can add a few).
    lag = [np.abs(joints[-1] - actions[-steps_back, 7:13]).max() for steps_back in range(2, 9)]
    assert min(lag) < 0.01, lag
    assert np.all(robot1_y < -0.3)  # robot1's tool, in robot0's frame: on robot1's side (its base at y = -0.6)


def test_the_recorders_command_line_records_a_catalog_task_and_refuses_another(rig_file, tmp_path, capsys):
    from server.cli import rig_record

    config, out = rig_file, tmp_path / "cup.hdf5"
    rig_record.main(["--rig-config", str(config), "--task", "rig.cup-inversion", "--out", str(out), "--scripted",
                     "--segment-s", str(SEGMENT_S), "--approach-s", "1.0"])
    assert f"encore demos add {out} --task rig.cup-inversion" in capsys.readouterr().out
    with h5py.File(out, "r") as f:
        assert list(f["data"]) == ["demo_0"] and "cam_high_image" in f["data/demo_0/obs"]
    with pytest.raises(SystemExit, match="mw.pick-place is not a rig task"):
        rig_record.main(["--rig-config", str(config), "--task", "mw.pick-place", "--out", str(out), "--scripted"])


def test_the_recorded_tool_poses_are_what_eef_reports_at_those_joints(rig, recorded):
    """The followers put back at recorded joints: eef() and gripper() say what the file says there."""
    path, _ = recorded
    with h5py.File(path, "r") as f:
        obs = {key: f["data/demo_0/obs"][key][()] for key in f["data/demo_0/obs"] if key.startswith("robot")}
    backend = RigBackend("cube_handover", 0, horizon=10, cameras=CAMERAS, scene={}, config=rig)
    try:
        for t in (0, len(obs["robot0_joint_pos"]) // 3, 2 * len(obs["robot0_joint_pos"]) // 3):
            for i, unit in enumerate(backend.units):
                unit.start_joints(obs[f"robot{i}_joint_pos"][t], 0.6)
                unit.start_jaw(obs[f"robot{i}_gripper_qpos"][t][0] * 2, 0.6)
            time.sleep(1.0)
            settled = time.monotonic() + 6.0  # the wrist may take longer coming from afar (or on a busy machine)
            while time.monotonic() < settled and any(np.abs(unit.joints() - obs[f"robot{i}_joint_pos"][t]).max()
                                                     >= JOINT_TOLERANCE_RAD for i, unit in enumerate(backend.units)):
                time.sleep(0.1)
            for i, unit in enumerate(backend.units):
                assert np.abs(unit.joints() - obs[f"robot{i}_joint_pos"][t]).max() < JOINT_TOLERANCE_RAD
                eef = backend.eef(i)
                assert np.linalg.norm(eef["pos"] - obs[f"robot{i}_eef_pos"][t]) < POSITION_TOLERANCE_M, (t, i)
                assert angle_deg(eef["quat"], obs[f"robot{i}_eef_quat"][t]) < ANGLE_TOLERANCE_DEG, (t, i)
                width = backend.gripper(i)["width"]
                assert abs(width - 2 * obs[f"robot{i}_gripper_qpos"][t][0]) < POSITION_TOLERANCE_M, (t, i)
    finally:
        backend.close()


def test_the_packs_act_rows_replay_through_act_on_the_rig(rig, recorded):
    """act() takes the rows a pack ships one after another from the recorded start (none is a step beyond its
    limit) and the arms end where the recording did."""
    from worker.distill import actions as pack_actions, reader

    path, _ = recorded
    demo_file = reader.read(path)
    (demo,) = demo_file.demos
    rows, _ = pack_actions.for_pack("rig", demo_file.producer, demo.actions, demo.arms, None, demo_file.control_period)
    backend = RigBackend("cube_handover", 0, horizon=len(rows) + 10, cameras=CAMERAS, scene={}, config=rig)
    try:
        for i, unit in enumerate(backend.units):
            unit.start_joints(demo.arms[f"robot{i}"].joints[0], 0.6)
        time.sleep(1.0)
        for row in rows:
            backend.act(list(row))
        time.sleep(0.5)
        for i in range(2):
            assert np.linalg.norm(backend.eef(i)["pos"] - demo.arms[f"robot{i}"].eef_pos[-1]) < 0.01, i
    finally:
        backend.close()


def test_driver_leaders_in_gravity_compensation_drive_the_followers(rig, tmp_path):
    """The hardware path with simulated leader controllers: each leader, posed by the 'operator', is configured
    with the leader end effector in external-effort mode at zero effort, and the followers take its joints."""
    import trossen_arm as ta

    from worker.rig.leaders import DriverLeaders

    poses = [[0.3, 1.0, 1.0, -0.9, 0.2, 0.1, 0.02], [-0.3, 1.1, 0.9, -0.8, -0.2, 0.3, 0.01]]
    try:
        leaders = SimulatedRig(tmp_path / "leaders", hosts=LEADER_HOSTS).start()
    except SimulatorUnavailable as exc:
        pytest.skip(f"the simulated leader controllers cannot start here: {exc}")
    try:
        for host, pose in zip(LEADER_HOSTS, poses):
            driver = ta.TrossenArmDriver()
            driver.configure(ta.Model.wxai_v0, ta.StandardEndEffector.wxai_v0_leader, host, True, 5.0)
            driver.set_all_modes(ta.Mode.position)
            driver.set_all_positions(pose, 1.0, True)
            driver.cleanup()
        probe = DriverLeaders(list(LEADER_HOSTS), 1.0)
        probe.start()
        try:
            assert all(set(d.get_modes()) == {ta.Mode.external_effort} for d in probe.drivers)
            (joints0, jaw0), _ = probe.command(0.0)
        finally:
            probe.close()
        assert np.abs(joints0 - poses[0][:6]).max() < 0.002 and jaw0 == pytest.approx(0.04, abs=0.002)
        (episode,) = record(rig, "cube_handover", "x", [DriverLeaders(list(LEADER_HOSTS), 1.0)], tmp_path / "led.hdf5",
                            approach_s=1.5)
    finally:
        leaders.stop()
    for i, pose in enumerate(poses):  # the leaders' readings (where they hold, within a sag) are the followers' joints
        commanded = np.stack(episode.actions)[:, 7 * i:7 * i + 7]
        assert np.abs(commanded[-1, :6] - pose[:6]).max() < 0.02 and commanded[-1, 6] == pytest.approx(2 * pose[6], abs=0.002)
        assert np.abs(episode.obs[f"robot{i}_joint_pos"][-1] - commanded[-3, :6]).max() < 0.01
        assert episode.obs[f"robot{i}_gripper_qpos"][-1][0] == pytest.approx(pose[6], abs=0.002)


@pytest.fixture
def rig_admin(client, sessions):
    from core.database import transaction
    from server.auth.service import create_key

    with transaction(sessions) as session:
        _, admin = create_key(session, "admin", [])
        _, agent = create_key(session, "agent", [CELL])
    return admin, agent


@pytest.fixture
def plain_worker(settings, monkeypatch):
    """A worker with no rig configured: it runs no rig episode, but distils a rig's recordings."""
    from worker.main import WorkerLoop, capabilities

    monkeypatch.delenv(rig_config.ENV_VAR, raising=False)
    loop = WorkerLoop(settings, "plain-worker")
    loop.capabilities = capabilities()
    assert "rig" not in loop.capabilities
    yield loop
    loop.close()


def test_an_uploaded_recording_gives_the_k3_cell_a_pack_in_the_apis_terms(client, rig_admin, recorded, plain_worker,
                                                                          sessions):
    from core import jobs

    admin, agent = rig_admin
    path, episode = recorded
    response = upload(client, admin, path.read_bytes(), TASK)
    assert response.status_code == 202, response.text
    assert jobs.claim_job(sessions, "libero-worker", 30, backends={"libero"}) is None  # cannot read the rig's files
    assert plain_worker.step_job()
    job = client.get(f"{API}/jobs/{response.json()['id']}", headers=auth(admin)).json()
    assert job["state"] == "done", job
    assert CELL in job["result"]["cells"] and "rig.cube-handover.stock.k0" not in job["result"]["cells"]
    (listed,) = client.get(f"{API}/cells/{CELL}/packs", headers=auth(agent)).json()
    files = f"{API}/cells/{CELL}/packs/{listed['sha256']}/files"
    pack = json.loads(client.get(f"{files}/pack.json", headers=auth(agent)).content)
    assert pack["cameras"] == sorted(CAMERAS) and pack["arms"] == ["robot0", "robot1"]
    assert pack["control_period_s"] == 0.05 and pack["steps"] == len(episode)
    with h5py.File(path, "r") as f:
        obs = {key: f["data/demo_0/obs"][key][()] for key in f["data/demo_0/obs"]}
    for keyframe in pack["keyframes"]:  # every number is the file's, which are the API's (test above)
        t = keyframe["t"]
        for i in range(2):
            state = keyframe["state"][f"robot{i}"]
            assert np.abs(np.subtract(state["eef_pos"], obs[f"robot{i}_eef_pos"][t])).max() < 1e-5
            assert angle_deg(state["eef_quat"], obs[f"robot{i}_eef_quat"][t]) < 0.01
            assert state["gripper_width"] == pytest.approx(2 * obs[f"robot{i}_gripper_qpos"][t][0], abs=1e-5)
        image = client.get(f"{files}/{keyframe['views']['cam_high']}", headers=auth(agent)).content
        stored = cv2.imdecode(np.frombuffer(image, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
        captured = obs["cam_high_image"][t]  # upright, as capture() returned it
        assert np.abs(stored.astype(float) - captured).mean() < 1.0
        assert np.abs(stored[::-1].astype(float) - captured).mean() > 5.0  # not the picture upside down
    # The handover's jaw events, in order: robot0 closes on the cube, robot1 opens, closes, robot0 lets go.
    events = json.loads(client.get(f"{files}/events.json", headers=auth(agent)).content)["events"]
    assert [(e["arm"], e["kind"]) for e in events] == [("robot0", "close"), ("robot1", "open"),
                                                       ("robot1", "close"), ("robot0", "open")]
    assert events[0]["width_before"] > 0.05 and events[0]["width_after"] < 0.005
    # act()'s rows: the next step's recorded tool pose (robot0's frame) and the jaw width commanded, in
    # order, a step farther than act() takes split into equal ones.
    actions = np.load(io.BytesIO(client.get(f"{files}/actions.npy", headers=auth(agent)).content))
    assert actions.shape[1] == 14 and pack["actions"]["components"][6] == "robot0 jaw: the jaw width commanded, metres"
    assert actions.shape[0] > len(episode)  # the scripted leader moves faster than act() steps
    for i in range(2):
        path = np.vstack([obs[f"robot{i}_eef_pos"][0], actions[:, 7 * i:7 * i + 3]])
        assert np.linalg.norm(np.diff(path, axis=0), axis=1).max() <= descriptor("rig").act_step_m + 1e-9
    # Each step's own row (the last of its split) in order: both arms' next recorded positions and jaw commands.
    commanded = np.stack(episode.actions)
    columns = [0, 1, 2, 6, 7, 8, 9, 13]
    row = 0
    for t in range(len(episode) - 1):
        expected = np.concatenate([np.append(obs[f"robot{i}_eef_pos"][t + 1], commanded[t, 7 * i + 6]) for i in range(2)])
        while not np.allclose(actions[row, columns], expected, atol=1e-9):
            row += 1  # IndexError: a step's row missing, or out of order


def test_a_cup_inversion_recording_gives_its_k3_cell_a_pack(client, rig_admin, cup_recorded, plain_worker):
    admin, _ = rig_admin
    response = upload(client, admin, cup_recorded.read_bytes(), "rig.cup-inversion")
    assert response.status_code == 202, response.text
    assert plain_worker.step_job()
    job = client.get(f"{API}/jobs/{response.json()['id']}", headers=auth(admin)).json()
    assert job["state"] == "done" and "rig.cup-inversion.stock.k3" in job["result"]["cells"], job
    (listed,) = client.get(f"{API}/cells/rig.cup-inversion.stock.k3/packs", headers=auth(admin)).json()
    files = f"{API}/cells/rig.cup-inversion.stock.k3/packs/{listed['sha256']}/files"
    events = json.loads(client.get(f"{files}/events.json", headers=auth(admin)).content)["events"]
    assert [(e["arm"], e["kind"]) for e in events] == [("robot1", "close"), ("robot1", "open")]  # robot0's jaw stays shut


def test_a_rig_recording_without_its_frames_or_of_another_task_is_refused(client, rig_admin, recorded, plain_worker,
                                                                          tmp_path):
    admin, _ = rig_admin
    path, _ = recorded
    framesless = tmp_path / "no-frames.hdf5"
    framesless.write_bytes(path.read_bytes())
    with h5py.File(framesless, "r+") as f:
        for cam in CAMERAS:
            del f[f"data/demo_0/obs/{cam}_image"]
    for data, task, reason in ((framesless.read_bytes(), TASK, "cannot be replayed"),
                               (path.read_bytes(), "rig.cup-inversion", "records environment 'cube_handover'")):
        response = upload(client, admin, data, task)
        assert response.status_code == 202, response.text
        assert plain_worker.step_job()
        job = client.get(f"{API}/jobs/{response.json()['id']}", headers=auth(admin)).json()
        assert job["state"] == "failed" and reason in job["error"] and job["attempt"] == 1, job
    truncated = upload(client, admin, b"GIF89a" + path.read_bytes()[6:], TASK)
    assert truncated.status_code == 422 and "not an HDF5 file" in truncated.json()["detail"]
    assert client.get(f"{API}/cells/{CELL}/packs", headers=auth(admin)).json() == []
