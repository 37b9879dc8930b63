"""Scripted robosuite demonstrations end to end: recorded with success, read back, distilled into a pack
whose keyframes hold the gripper events, and drawn again from their states alone.

Rendering every step is what costs here (llvmpipe), so only Lift is recorded with images (through
`record`, as `encore demos record` does); Door and TwoArmHandover are recorded as states only, the way
many published datasets come, and the distiller draws their views with the backend's render_state.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from server.catalog.builtin import backend_of, task_by_id
from worker.backends import descriptor
from worker.demos import hdf5
from worker.demos.record import DEMO_SEEDS_FROM, record
from worker.demos.robosuite_scripted import demonstrate
from worker.distill.pack import build
from worker.distill.reader import read
from worker.distill.render import StateRenderer

IMAGE_SIZE = 48


def demo_cameras(task) -> list[str]:
    return descriptor(backend_of(task)).cameras_for_demos(task.env_name)
ARMS = {"rs.lift": ["robot0"], "rs.door": ["robot0"], "rs.two-arm-handover": ["robot0", "robot1"]}
RENDER_CAMERAS = {"rs.door": ["agentview"], "rs.two-arm-handover": ["robot1_eye_in_hand"]}


@pytest.fixture(scope="module")
def demo_files(tmp_path_factory) -> dict[str, object]:
    folder = tmp_path_factory.mktemp("robosuite_demos")
    files = {"rs.lift": folder / "lift.hdf5"}
    record(task_by_id("rs.lift"), 1, files["rs.lift"], backend="robosuite", image_size=IMAGE_SIZE)
    for task_id in ("rs.door", "rs.two-arm-handover"):
        task = task_by_id(task_id)
        episode = demonstrate(task.env_name, DEMO_SEEDS_FROM, cameras=[], max_steps=task.horizon)
        assert episode.success, task_id
        files[task_id] = folder / f"{task_id}.hdf5"
        hdf5.write(files[task_id], backend=backend_of(task), env_name=task.env_name, env_kwargs={},
                   instruction=task.intent, episodes=[episode])
    return files


@pytest.fixture(scope="module")
def packs(demo_files) -> dict[str, object]:
    """One full pack per task, its views drawn from the states where the file has no images."""
    built = {}
    for task_id, path in demo_files.items():
        task, demo_file = task_by_id(task_id), read(path)
        renderer = StateRenderer("robosuite", task.env_name, cameras=RENDER_CAMERAS[task_id], size=IMAGE_SIZE) \
            if task_id in RENDER_CAMERAS else None
        try:
            built[task_id] = build(demo_file, demo_file.demos[0], intent=task.intent, renderer=renderer)
        finally:
            if renderer is not None:
                renderer.close()
    return built


def _states_only_copy(source, target) -> None:
    """The same file without its images."""
    with h5py.File(source, "r") as src, h5py.File(target, "w") as dst:
        data = dst.create_group("data")
        for name, value in src["data"].attrs.items():
            data.attrs[name] = value
        for key, demo in src["data"].items():
            group = data.create_group(key)
            for name, value in demo.attrs.items():
                group.attrs[name] = value
            for name in ("actions", "states", "rewards", "dones"):
                src.copy(demo[name], group, name)
            obs = group.create_group("obs")
            for name in demo["obs"]:
                if not name.endswith("_image"):
                    src.copy(demo["obs"][name], obs, name)


@pytest.mark.parametrize("task_id", list(ARMS))
def test_a_demonstration_is_recorded_with_success_and_reads_back(demo_files, task_id):
    task = task_by_id(task_id)
    with h5py.File(demo_files[task_id], "r") as f:
        demo = f["data/demo_0"]
        assert demo["dones"][-1] == 1 and demo["rewards"][-1] == 1.0 and demo["rewards"][0] == 0.0
        assert demo.attrs["model_file"].startswith("<mujoco")
    demo_file = read(demo_files[task_id])
    assert demo_file.backend == "robosuite" and demo_file.env_name == task.env_name
    assert demo_file.control_period == pytest.approx(0.05)
    demo = demo_file.demos[0]
    assert sorted(demo.arms) == ARMS[task_id] and demo.length < task.horizon
    assert demo.actions.shape == (demo.length, 7 * len(ARMS[task_id]))
    assert set(np.unique(demo.actions[:, 6::7])) <= {-1.0, 0.0, 1.0}  # each arm's jaw command
    for signals in demo.arms.values():
        assert signals.eef_pos.shape == (demo.length, 3) and signals.joints.shape == (demo.length, 7)
        assert np.all((signals.gripper_width > -0.001) & (signals.gripper_width < 0.081))
    if task_id == "rs.lift":
        assert set(demo.images) == set(demo_cameras(task))
        assert all(frames.shape == (demo.length, IMAGE_SIZE, IMAGE_SIZE, 3) for frames in demo.images.values())
    else:
        assert not demo.images and demo.states.shape[0] == demo.length


@pytest.mark.parametrize("task_id", list(ARMS))
def test_the_pack_keeps_the_gripper_events_as_keyframes(packs, task_id):
    pack = packs[task_id]
    body = json.loads(pack.files["pack.json"])
    events = json.loads(pack.files["events.json"])["events"]
    keyframes = {k["t"]: k["selected_by"] for k in body["keyframes"]}
    closes = [e for e in events if e["kind"] == "close"]
    assert {e["arm"] for e in closes} == set(ARMS[task_id])  # every hand closed, on something
    assert all(0.02 < e["width_after"] < e["width_before"] - 0.02 for e in closes)
    assert all("gripper" in keyframes[e["t"]] for e in events)
    if task_id == "rs.two-arm-handover":  # robot0 let go once robot1 had the hammer
        opens = [e for e in events if e["kind"] == "open" and e["arm"] == "robot0"]
        assert opens and opens[-1]["t"] > max(e["t"] for e in closes if e["arm"] == "robot1")
    cameras = RENDER_CAMERAS.get(task_id) or demo_cameras(task_by_id(task_id))
    assert body["cameras"] == sorted(cameras)
    assert all(f"keyframes/t{t:04d}_{cam}.png" in pack.files for t in keyframes for cam in cameras)


def test_a_states_only_copy_renders_the_recorded_views(demo_files, tmp_path):
    task = task_by_id("rs.lift")
    copy = tmp_path / "states_only.hdf5"
    _states_only_copy(demo_files["rs.lift"], copy)
    recorded = read(demo_files["rs.lift"]).demos[0]
    demo_file = read(copy)
    demo = demo_file.demos[0]
    assert not demo.images and demo.states is not None
    # a fresh backend of another seed: the demonstration's own model (its cube's size) is loaded from the file
    renderer = StateRenderer("robosuite", task.env_name, cameras=demo_cameras(task), size=IMAGE_SIZE)
    try:
        steps = [0, demo.length // 2, demo.length - 1]
        views = renderer.views(demo, steps)
        pack = build(demo_file, demo, intent=task.intent, renderer=renderer)
    finally:
        renderer.close()
    for t in steps:
        for cam, image in views[t].items():
            difference = np.abs(image.astype(int) - recorded.images[cam][t].astype(int))
            assert difference.mean() < 0.5 and (difference.max(axis=-1) > 30).mean() < 0.001, (t, cam)
    keyframes = json.loads(pack.files["pack.json"])["keyframes"]
    assert all(set(k["views"]) == set(demo_cameras(task)) for k in keyframes)
