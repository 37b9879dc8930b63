"""The rig backend through Trossen's real driver against trossen-arm-sim controllers (one per arm, on
127.0.0.2 and 127.0.0.3), with the simulated camera source. Skipped, saying why, where the simulated
controllers cannot start."""

from __future__ import annotations

import hashlib
import textwrap
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

pytest.importorskip("trossen_arm", reason="the rig extra is not installed (pip install -e '.[rig]')")

from worker.backends import EpisodeEnded  # noqa: E402
from worker.backends.rig import RigBackend, RigBusy  # noqa: E402
from worker.rig import config as rig_config  # noqa: E402
from worker.rig.simulator import SimulatedRig, SimulatorUnavailable  # noqa: E402

CAMERAS = ["cam_high", "cam_front", "cam_left", "cam_right"]
# The tool pitched 60 degrees down from pointing forward, the jaw closing along robot0's y (the WidowX AI's
# wrist cannot point the tool straight down over most of the table).
FORWARD = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
PITCHED = Rotation.from_euler("y", 60, degrees=True).as_matrix() @ FORWARD


@pytest.fixture(scope="module")
def sim_rig(tmp_path_factory):
    try:
        rig = SimulatedRig(tmp_path_factory.mktemp("rig")).start()
    except SimulatorUnavailable as exc:
        pytest.skip(f"the simulated WidowX AI controllers cannot start here: {exc}")
    yield rig
    rig.stop()


@pytest.fixture
def backend(sim_rig):
    made = RigBackend("cube_handover", 1, horizon=4000, cameras=CAMERAS, scene={},
                      config=rig_config.load(sim_rig.config_path))
    yield made
    made.close()


def settled(backend, arm, seconds=0.3):
    before = backend.eef(arm)["pos"]
    time.sleep(seconds)
    return float(np.linalg.norm(backend.eef(arm)["pos"] - before))


def at_rest(backend, arm, timeout=10.0) -> np.ndarray:
    """Where the tool comes to rest: still within 0.2 mm over three windows of 0.2 s running. The simulated
    controllers step in real time but fall behind on a busy machine, so a single still window can be a
    stalled simulator, not a settled arm."""
    deadline, still = time.monotonic() + timeout, 0
    while still < 3 and time.monotonic() < deadline:
        still = still + 1 if settled(backend, arm, 0.2) < 0.0002 else 0
    assert still == 3, "the arm did not come to rest"
    return backend.eef(arm)["pos"]


def test_both_arms_report_their_tool_in_robot0s_frame(backend):
    for arm, y in (("robot0", 0.0), ("robot1", -0.6)):
        eef = backend.eef(arm)
        assert eef["pos"].shape == (3,) and abs(eef["pos"][1] - y) < 0.02, eef  # robot1's base is 0.6 m to the right
        R = backend.tool_rotation(arm)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0
        w, x, yq, z = eef["quat"]
        assert abs(w * w + x * x + yq * yq + z * z - 1) < 1e-6
        jaw = backend.gripper(arm)
        assert 0 <= jaw["width"] <= 0.09 and 0 <= jaw["effort"] <= 1
    assert backend.arm_index(1) == 1 and backend.arms == ("robot0", "robot1")


def test_move_reaches_targets_on_both_arms_with_a_pitched_tool(backend):
    residual = backend.move([0.30, 0.0, 0.20], PITCHED, arm="robot0")
    assert residual < 0.005
    assert np.linalg.norm(backend.eef(0)["pos"] - [0.30, 0.0, 0.20]) < 0.005
    assert np.allclose(backend.tool_rotation(0), PITCHED, atol=0.05)
    residual = backend.move([0.30, -0.55, 0.15], PITCHED, arm=1)  # robot1, commanded in robot0's frame
    assert residual < 0.005 and abs(backend.eef(1)["pos"][1] + 0.55) < 0.005
    assert backend.steps > 0 and backend.sim_time == pytest.approx(backend.steps * 0.05)


def test_move_path_passes_through_its_points_and_ends_at_the_last(backend):
    backend.move([0.30, 0.0, 0.20], PITCHED, arm=0)
    residual = backend.move_path([[0.30, 0.05, 0.20], [0.35, 0.05, 0.15], [0.35, 0.0, 0.12]], PITCHED, arm=0)
    assert residual < 0.005 and np.linalg.norm(backend.eef(0)["pos"] - [0.35, 0.0, 0.12]) < 0.005


def test_grip_opens_and_closes_the_jaw(backend):
    assert backend.grip(0.06, arm=0) == pytest.approx(0.06, abs=0.003)
    assert backend.gripper(0)["width"] == pytest.approx(0.06, abs=0.003)
    assert backend.grip(0.0, arm=0) < 0.003
    assert backend.grip(1.0, arm=0) == pytest.approx(0.088, abs=0.004)  # held to the jaw's travel


def test_refusals_are_api_errors_and_nothing_moves(backend):
    backend.move([0.30, 0.0, 0.20], PITCHED, arm=0)
    before = at_rest(backend, 0)
    with pytest.raises(ValueError, match="outside the rig's workspace"):
        backend.move([0.30, 0.0, -0.05], arm=0)  # under the table
    with pytest.raises(ValueError, match="outside the rig's workspace"):
        backend.move_path([[0.3, 0.0, 0.2], [2.0, 0.0, 0.2]], arm=0)  # the whole path is checked first
    with pytest.raises(ValueError, match="refused the motion"):
        backend.move([0.62, 0.2, 0.58], PITCHED, arm=0)  # inside the box, beyond the arm's reach
    with pytest.raises(ValueError, match="rotation matrix"):
        backend.move([0.3, 0.0, 0.2], np.eye(3) * 2, arm=0)
    with pytest.raises(ValueError, match="unknown arm"):
        backend.eef("robot2")
    with pytest.raises(ValueError, match="finite"):
        backend.grip(float("nan"), arm=0)
    assert np.linalg.norm(at_rest(backend, 0) - before) < 0.002  # a refused motion that started would go cm


def test_a_controller_fault_ends_the_episode_as_arm_fault_and_halts_the_arms(sim_rig, backend):
    at_rest(backend, 0)  # not still settling from the previous test
    backend.move([0.30, -0.55, 0.20], arm=1)
    sim_rig.fault(1)  # robot1's controller: joint overheated
    time.sleep(0.3)
    with pytest.raises(EpisodeEnded) as ended:
        backend.move([0.30, -0.60, 0.25], arm=1)
    assert ended.value.reason == "arm_fault" and "robot1" in ended.value.detail
    assert settled(backend, 0) < 0.001  # robot0 holds still


def test_the_watchdog_stops_a_motion_at_once_and_the_arm_holds(backend):
    backend.move([0.22, 0.0, 0.12], PITCHED, arm=0)
    started = time.monotonic()
    backend.watchdog = lambda: "wall_clock" if time.monotonic() - started > 0.3 else None
    with pytest.raises(EpisodeEnded) as ended:
        backend.move([0.42, 0.0, 0.12], PITCHED, arm=0)  # 0.2 m: 0.8 s at the speed limit
    assert ended.value.reason == "wall_clock" and time.monotonic() - started < 0.6
    backend.watchdog = None
    assert at_rest(backend, 0)[0] < 0.36  # it comes to rest well short of the target, and holds there


def test_one_episode_at_a_time_per_rig(sim_rig, backend):
    import dataclasses
    import threading

    config = dataclasses.replace(rig_config.load(sim_rig.config_path), lock_wait_s=0.5)
    started = time.monotonic()
    with pytest.raises(RigBusy, match="one at a time"):  # a second episode waits for the rig, then gives up
        RigBackend("cube_handover", 2, horizon=10, cameras=CAMERAS, scene={}, config=config)
    assert time.monotonic() - started >= 0.5
    threading.Timer(0.3, backend.close).start()  # the first episode ends: the waiting one gets the rig
    second = RigBackend("cube_handover", 3, horizon=10, cameras=CAMERAS, scene={},
                        config=dataclasses.replace(config, lock_wait_s=10))
    second.close()


def test_the_initial_state_has_every_cameras_frame_and_both_arms(backend):
    state = backend.initial_state()
    assert set(state["frames"]) == set(CAMERAS) and set(state["arms"]) == {"robot0", "robot1"}
    assert len(state["arms"]["robot1"]["joints"]) == 6
    frame = state["frames"]["cam_high"]
    assert frame["rgb"].shape == (256, 256, 3) and frame["depth"].shape == (256, 256)


def test_construction_refuses_unknown_tasks_cameras_and_scene_overrides(sim_rig):
    config = rig_config.load(sim_rig.config_path)
    with pytest.raises(ValueError, match="unknown rig task"):
        RigBackend("lift", 1, horizon=10, cameras=CAMERAS, scene={}, config=config)
    with pytest.raises(ValueError, match="no camera"):
        RigBackend("cube_handover", 1, horizon=10, cameras=["agentview"], scene={}, config=config)
    with pytest.raises(ValueError, match="no scene overrides"):
        RigBackend("cube_handover", 1, horizon=10, cameras=CAMERAS, scene={"layout": "pos"}, config=config)


# --- whole episodes: a jailed program against the simulated rig -----------------------------------------
def rig_spec(source: str, **budgets):
    from worker.episode import EpisodeSpec

    source = textwrap.dedent(source)
    return EpisodeSpec(backend="rig", env_name="cube_handover", seed=1, horizon=4000, cameras=CAMERAS,
                       source=source, sha256=hashlib.sha256(source.encode()).hexdigest(), budgets=budgets)


@pytest.fixture
def rig_env(sim_rig, monkeypatch):
    monkeypatch.setenv(rig_config.ENV_VAR, str(sim_rig.config_path))
    monkeypatch.delenv("ENCORE_PERCEPTION_URL", raising=False)


def test_a_program_runs_on_the_simulated_rig_and_nobody_but_a_judge_says_it_succeeded(rig_env, runner):
    result = runner.run(rig_spec("""
        def run(api):
            frame = api.capture("cam_high")
            print("frame", frame["rgb"].shape, frame["K"][0][0] > 0)
            api.move([0.30, 0.0, 0.20], [[0.0, 0.866, 0.5], [1.0, 0.0, 0.0], [0.0, 0.5, -0.866]], arm="robot0")
            api.grip(0.05, arm=0)
            api.move([0.30, -0.55, 0.20], arm="robot1")
            try:
                api.sam3("red cube", cam="cam_high")
            except Exception as exc:
                print(type(exc).__name__, exc)
            try:
                api.move([0.3, 0.0, -0.2], arm=0)
            except Exception as exc:
                print(type(exc).__name__, exc)
    """, wall_seconds=60))
    assert result.exit_reason == "returned", (result.error, result.output)
    assert result.success is None  # no predicate on the rig: a person judges
    assert "frame [256, 256, 3] True" in result.output or "frame (256, 256, 3) True" in result.output
    assert "ApiError sam3 and ground are unavailable" in result.output  # no renderer oracle on the rig
    assert "outside the rig's workspace" in result.output
    state = result.environment["initial_state"]
    assert set(state["frames"]) == set(CAMERAS) and set(state["arms"]) == {"robot0", "robot1"}
    assert result.environment["versions"]["trossen_arm"] == "1.11.0"
    assert result.environment["versions"]["controllers"] == ["1.11.0", "1.11.0"]


def test_the_episodes_wall_clock_reaches_into_a_motion(rig_env, runner):
    started = time.monotonic()
    result = runner.run(rig_spec("""
        def run(api):
            R = [[0.0, 0.866, 0.5], [1.0, 0.0, 0.0], [0.0, 0.5, -0.866]]
            while True:
                api.move([0.22, 0.0, 0.12], R, arm=0)
                api.move([0.42, 0.0, 0.12], R, arm=0)
    """, wall_seconds=3))
    assert result.exit_reason == "wall_clock" and "arms halted" in result.error
    assert time.monotonic() - started < 15


def test_capabilities_declare_the_rig_only_where_a_rig_is_configured(sim_rig, monkeypatch):
    from worker.main import capabilities

    monkeypatch.delenv(rig_config.ENV_VAR, raising=False)
    assert "rig" not in capabilities()
    monkeypatch.setenv(rig_config.ENV_VAR, str(sim_rig.config_path))
    assert capabilities()["rig"]["trossen_arm"] == "1.11.0"
