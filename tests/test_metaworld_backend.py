"""The Meta-World backend on its own: motion, jaw, and camera geometry checked against MuJoCo."""

import mujoco
import numpy as np
import pytest

from worker.backends.metaworld import MetaWorldBackend


@pytest.fixture
def backend():
    b = MetaWorldBackend("pick-place-v3", 51, horizon=500, cameras=["corner", "corner3", "topview"], scene={})
    yield b
    b.close()


def test_move_reaches_the_target_and_reports_the_residual(backend):
    start = backend.eef()["pos"]
    target = start + np.array([0.08, 0.05, -0.06])
    residual = backend.move(list(target))
    assert residual < 0.004
    assert residual == pytest.approx(np.linalg.norm(target - backend.eef()["pos"]))
    assert backend.steps < 60


def test_an_unreachable_target_stops_early_with_its_residual(backend):
    residual = backend.move([0.0, 0.6, -0.5])  # under the table
    assert residual > 0.1 and backend.steps < 150


def test_the_jaw_opens_and_closes(backend):
    assert backend.grip(0.1) == pytest.approx(0.094, abs=0.002)
    assert backend.gripper()["effort"] == 0.0
    assert backend.grip(0.0) == pytest.approx(0.024, abs=0.002)
    assert backend.gripper()["effort"] > 0.5
    assert backend.grip(0.06) == pytest.approx(0.06, abs=0.005)


@pytest.mark.parametrize("cam", ["corner", "corner3", "topview"])
def test_deprojected_pixels_match_mujoco_rays(backend, cam):
    frame = backend.capture(cam)
    assert frame["rgb"].shape == (256, 256, 3) and frame["depth"].shape == (256, 256)
    K, T = frame["K"], frame["T_base_cam"]
    errors = []
    for u, v in [(40, 60), (128, 128), (200, 90), (90, 210), (230, 230)]:
        z = float(frame["depth"][v, u])
        point = T @ np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z, 1.0])
        direction = T[:3, :3] @ np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0])
        direction /= np.linalg.norm(direction)
        geom = np.zeros(1, np.int32)
        distance = mujoco.mj_ray(backend.model, backend.data, T[:3, 3], direction,
                                 np.array([1, 1, 1, 0, 0, 0], np.uint8), 1, -1, geom)
        if distance < 0:
            continue
        errors.append(np.linalg.norm(point[:3] - (T[:3, 3] + distance * direction)))
    assert len(errors) >= 3
    assert max(errors) < 0.002


def test_the_same_seed_gives_the_same_scene_and_another_seed_another():
    scenes = []
    for seed in (51, 51, 52):
        b = MetaWorldBackend("pick-place-v3", seed, horizon=500, cameras=["corner"], scene={})
        scenes.append(b.data.body("obj").xpos.copy())
        b.close()
    assert np.array_equal(scenes[0], scenes[1]) and not np.allclose(scenes[0], scenes[2])


def test_unknown_tasks_and_overrides_are_refused():
    with pytest.raises(ValueError, match="unknown Meta-World task"):
        MetaWorldBackend("fly-v3", 51, horizon=500, cameras=[], scene={})
    with pytest.raises(ValueError, match="scene overrides are"):
        MetaWorldBackend("pick-place-v3", 51, horizon=500, cameras=[], scene={"layout": "sideways"})
    with pytest.raises(ValueError, match="unknown arm"):
        MetaWorldBackend("pick-place-v3", 51, horizon=500, cameras=[], scene={}).eef("left")


@pytest.mark.parametrize("task", ["pick-place-v3", "drawer-open-v3", "button-press-topdown-v3"])
def test_the_pos_axis_puts_the_object_outside_its_stock_range(task):
    for seed in (51, 52, 53):
        b = MetaWorldBackend(task, seed, horizon=500, cameras=[], scene={"layout": "pos"})
        low, high = b.env._random_reset_space.low[0], b.env._random_reset_space.high[0]
        assert not low <= b.env._last_rand_vec[0] <= high
        assert abs(b.env._last_rand_vec[0]) < 0.4  # still on the table, within reach
        b.close()


def test_act_takes_metaworlds_own_action(backend):
    start = backend.eef()["pos"]
    for _ in range(10):
        backend.act([1.0, 0.0, 0.0, -1.0])
    assert backend.eef()["pos"][0] - start[0] > 0.05 and backend.steps == 10
    with pytest.raises(ValueError, match="4 numbers"):
        backend.act([1.0, 0.0])
