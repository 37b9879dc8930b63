"""Deprojection and the oracle perception, through the trusted API session on a real scene."""

import mujoco
import numpy as np
import pytest

from worker.backends.metaworld import MetaWorldBackend
from worker.perception import OraclePerception, Perception, PerceptionUnavailable
from worker.session import ApiSession

OBJECTS = {"puck": ["geom:objGeom"], "goal": ["site:goal"], "table": ["body:tablelink"]}


@pytest.fixture
def session():
    backend = MetaWorldBackend("pick-place-v3", 51, horizon=500, cameras=["corner", "corner3", "topview"], scene={})
    yield ApiSession(backend, {}, Perception(OBJECTS, environ={}))
    backend.close()


def call(session, name, *args):
    reply = session.serve(name, list(args))
    if "error" in reply:
        raise ValueError(reply["error"])
    return reply["ok"]


def test_capture_keeps_the_segmentation_in_the_worker(session):
    frame = call(session, "capture", "corner")
    assert set(frame) == {"cam", "rgb", "depth", "K", "T_base_cam", "time"}


@pytest.mark.parametrize("cam", ["corner", "corner3"])
def test_deproject_matches_mujoco_rays_within_2_mm(session, cam):
    frame = call(session, "capture", cam)
    model, data = session.backend.model, session.backend.data
    K, T = frame["K"], frame["T_base_cam"]
    errors = []
    for u, v in [(30, 40), (128, 128), (200, 100), (100, 220), (240, 30), (64, 180)]:
        try:
            point = call(session, "deproject", u, v, cam)
        except ValueError:  # the sky: no surface there
            continue
        ray = T[:3, :3] @ np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0])
        ray /= np.linalg.norm(ray)
        distance = mujoco.mj_ray(model, data, T[:3, 3], ray, np.array([1, 1, 1, 0, 0, 0], np.uint8), 1, -1,
                                 np.zeros(1, np.int32))
        if distance > 0:
            errors.append(np.linalg.norm(point - (T[:3, 3] + distance * ray)))
    assert len(errors) >= 4 and max(errors) <= 0.002, errors


def test_sam3_and_ground_find_the_puck_where_it_is(session):
    call(session, "capture", "corner")
    (mask,) = call(session, "sam3", "the red puck")
    assert mask["label"] == "puck" and mask["mask"].dtype == bool and mask["mask"].sum() > 20
    (box,) = call(session, "ground", "puck")
    u0, v0, u1, v1 = box["box"]
    rows, cols = np.nonzero(mask["mask"])
    assert (u0, v0, u1, v1) == (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
    points = np.array([call(session, "deproject", int(u), int(v)) for u, v in zip(cols[::3], rows[::3])])
    puck = session.backend.data.body("obj").xpos
    assert np.linalg.norm(np.median(points, axis=0)[:2] - puck[:2]) < 0.02  # its visible surface
    assert call(session, "sam3", "a banana") == []


def test_perception_needs_a_capture_and_vqa_needs_a_model(session):
    with pytest.raises(ValueError, match="no capture yet"):
        call(session, "ground", "puck")
    call(session, "capture", "corner")
    with pytest.raises(ValueError, match="no capture of camera 'topview'"):
        call(session, "ground", "puck", "topview")
    with pytest.raises(ValueError, match="vqa is unavailable"):
        call(session, "vqa", "is the puck red?")
    assert session.by_family["perception"] == 3  # refused perception calls still count


def test_deproject_refuses_pixels_without_a_surface(session):
    call(session, "capture", "corner")
    with pytest.raises(ValueError, match="outside"):
        call(session, "deproject", 400, 10)


def test_oracle_phrase_matching():
    oracle = OraclePerception({"drawer handle": ["geom:h"], "drawer": ["body:d"]})
    assert oracle._phrases("the Drawer Handle") == ["drawer handle"]  # the exact phrase alone
    assert oracle._phrases("handle") == ["drawer handle"]
    assert oracle._phrases("the drawer's front") == ["drawer"]
    assert oracle._phrases("the wooden drawer handle") == ["drawer handle"]  # its head noun, qualified
    assert oracle._phrases("drawer") == ["drawer"]
    # A compound with another head names another thing: not the drawer, nor its handle.
    assert oracle._phrases("drawer lock") == [] and oracle._phrases("drawer handle bar") == []
    both = OraclePerception({"red cube": [], "green cube": [], "cube stand": []})
    assert both._phrases("cube") == ["green cube", "red cube"]  # every phrase containing it, by specificity
    with pytest.raises(PerceptionUnavailable):
        oracle.answer({}, "what?")


def test_vqa_asks_a_vision_model_with_the_frame(monkeypatch):
    """Through the real SDK, at a local fake of the Messages API."""
    from tests.fake_anthropic import FakeMessagesAPI

    answer = [lambda body: [{"type": "text", "text": "The puck is red."}]]
    with FakeMessagesAPI(answer, overload_first=False) as fake:
        monkeypatch.setenv("ANTHROPIC_API_KEY", "sk-ant-vision")
        monkeypatch.setenv("ANTHROPIC_BASE_URL", fake.url)
        backend = MetaWorldBackend("pick-place-v3", 51, horizon=500, cameras=["corner"], scene={})
        try:
            session = ApiSession(backend, {}, Perception(OBJECTS))
            call(session, "capture", "corner")
            assert call(session, "vqa", "What colour is the puck?") == "The puck is red."
        finally:
            backend.close()
    (request,) = fake.requests
    image, question = request["messages"][0]["content"]
    assert image["type"] == "image" and image["source"]["media_type"] == "image/png"
    assert question == {"type": "text", "text": "What colour is the puck?"}


def test_a_model_server_can_stand_in_for_the_oracle():
    """ENCORE_PERCEPTION_URL: sam3 and ground are asked of a model server over HTTP."""
    import base64
    import threading
    import time

    import cv2
    import uvicorn
    from fastapi import FastAPI

    from tests.live import free_port

    seen = []
    app = FastAPI()

    @app.post("/ground")
    def ground(body: dict):
        seen.append(("ground", body["query"], base64.b64decode(body["image_png_base64"])[:4]))
        return {"results": [{"label": "puck", "score": 0.9, "box": [10, 20, 30, 40]}]}

    @app.post("/sam3")
    def sam3(body: dict):
        mask = np.zeros((256, 256), np.uint8)
        mask[20:40, 10:30] = 255
        return {"results": [{"label": "puck", "score": 0.8,
                             "mask_png_base64": base64.b64encode(cv2.imencode(".png", mask)[1].tobytes()).decode()}]}

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    backend = MetaWorldBackend("pick-place-v3", 51, horizon=500, cameras=["corner"], scene={})
    try:
        session = ApiSession(backend, {}, Perception(OBJECTS, environ={"ENCORE_PERCEPTION_URL": f"http://127.0.0.1:{port}"}))
        call(session, "capture", "corner")
        assert call(session, "ground", "puck") == [{"label": "puck", "score": 0.9, "box": [10, 20, 30, 40]}]
        (mask,) = call(session, "sam3", "puck")
        assert mask["mask"].sum() == 400 and mask["score"] == 0.8
    finally:
        backend.close()
        server.should_exit = True
        thread.join(10)
    assert seen == [("ground", "puck", b"\x89PNG")]
