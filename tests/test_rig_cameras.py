"""The rig's camera path without the arms: the calibration file, the simulated source (depth aligned to
colour, intrinsics and extrinsics that deproject a pixel onto the object it shows), and the RealSense
source's refusal when no such camera is connected."""

from __future__ import annotations

import json

import numpy as np
import pytest

from worker.perception import deproject
from worker.rig import config as rig_config
from worker.rig.cameras import CameraUnavailable, SimulatedSource
from worker.rig.simulator import SIM_RIG

CUBE_TOP = np.array([0.3, -0.1, 0.04])  # SIM_RIG's cube: centre (0.3, -0.1, 0.02), half-size 0.02
CUP_TOP = np.array([0.35, -0.6, 0.09])  # SIM_RIG's cup, in front of robot1


@pytest.fixture(scope="module")
def source():
    made = SimulatedSource(rig_config.parse(json.loads(json.dumps(SIM_RIG))))
    yield made
    made.close()


def centroid(rgb: np.ndarray, channel: int) -> tuple[float, float]:
    image = rgb.astype(int)
    others = np.max(np.delete(image, channel, axis=2), axis=2)
    mask = (image[..., channel] > 120) & (image[..., channel] - others > 60)
    rows, cols = np.nonzero(mask)
    assert rows.size > 10, "the object is not in view"
    return float(cols.mean()), float(rows.mean())


@pytest.mark.parametrize("cam", ["cam_high", "cam_front", "cam_left", "cam_right"])
def test_a_pixel_deprojects_onto_the_object_it_shows_from_every_camera(source, cam):
    frame = source.capture(cam)
    assert frame["rgb"].shape == (256, 256, 3) and frame["depth"].shape == (256, 256)
    assert frame["depth"].dtype == np.float32 and frame["depth"].max() < 10
    assert np.allclose(frame["T_base_cam"], rig_config.parse(SIM_RIG).camera(cam).T_base_cam)
    u, v = centroid(frame["rgb"], 0)  # the red cube
    point = deproject(frame, u, v)
    # The centroid of what a camera sees of the cube lies on its visible faces: within 3 cm of its top centre.
    assert np.linalg.norm(point - CUBE_TOP) < 0.03, (cam, point)


def test_the_overhead_camera_sees_the_cup_top_at_its_height(source):
    frame = source.capture("cam_high")
    point = deproject(frame, *centroid(frame["rgb"], 2))  # the blue cup, seen from above: its top disc
    assert np.linalg.norm(point[:2] - CUP_TOP[:2]) < 0.01 and abs(point[2] - CUP_TOP[2]) < 0.005


def test_capture_all_returns_every_configured_camera(source):
    assert set(source.capture_all()) == {"cam_high", "cam_front", "cam_left", "cam_right"}


@pytest.mark.parametrize("change, message", [
    (lambda d: d["arms"].pop(), "two arms"),
    (lambda d: d["arms"][0].update(base={"xyz": [0.1, 0, 0]}), "identity"),
    (lambda d: d["arms"][1].pop("ip"), "'ip'"),
    (lambda d: d["cameras"][0].update(T_base_cam=[[1, 0, 0], [0, 1, 0]]), "4x4"),
    (lambda d: d["cameras"][0].update(T_base_cam=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
     "not a rotation"),
    (lambda d: d.update(camera_source="webcam"), "camera_source"),
    (lambda d: d.update(safety={"max_speed": 1.0}), "unknown safety limits"),
    (lambda d: d.update(safety={"workspace_min": [0, 0, 1], "workspace_max": [1, 1, 0.5]}), "below"),
    (lambda d: d.update(safety={"max_jaw_m": 0.2}), "max_jaw_m"),
])
def test_a_wrong_calibration_file_is_refused_saying_what_is_wrong(change, message):
    document = json.loads(json.dumps(SIM_RIG))
    change(document)
    with pytest.raises(rig_config.ConfigError, match=message):
        rig_config.parse(document)


def test_no_config_and_an_unreadable_one_are_clear(tmp_path, monkeypatch):
    monkeypatch.delenv(rig_config.ENV_VAR, raising=False)
    with pytest.raises(rig_config.ConfigError, match="ENCORE_RIG_CONFIG"):
        rig_config.load()
    (tmp_path / "rig.json").write_text("{not json")
    with pytest.raises(rig_config.ConfigError, match="not JSON"):
        rig_config.load(tmp_path / "rig.json")


def test_a_realsense_that_is_not_connected_is_named():
    pytest.importorskip("pyrealsense2", reason="the rig extra is not installed")
    from worker.rig.cameras import RealSenseSource

    document = json.loads(json.dumps(SIM_RIG)) | {"camera_source": "realsense"}
    document["cameras"][0]["serial"] = "000000000000"
    with pytest.raises((CameraUnavailable, rig_config.ConfigError), match="000000000000|serial"):
        RealSenseSource(rig_config.parse(document))
