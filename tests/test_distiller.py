"""The distiller on real recorded demonstrations: what it selects, that it says nothing of meaning,
that it is deterministic, the variants, the key spellings it reads, and the whitelist validator."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading

import h5py
import numpy as np
import pytest

from worker.distill.pack import build
from worker.distill.reader import DemoFileError, read
from worker.distill.render import StateRenderer
from worker.distill.validate import InvalidPack, validate

INTENT = "Pick up the puck and place it at the goal."


def full_pack(path, index=0, renderer=None):
    demo_file = read(path)
    return build(demo_file, demo_file.demos[index], intent=INTENT, renderer=renderer)


def pack_json(pack) -> dict:
    return json.loads(pack.files["pack.json"])


def test_keyframes_are_the_ends_gripper_transitions_and_heading_breaks(pick_place_demos):
    demo = read(pick_place_demos).demos[0]
    pack = full_pack(pick_place_demos)
    body = pack_json(pack)
    steps = [k["t"] for k in body["keyframes"]]
    assert steps[0] == 0 and steps[-1] == demo.length - 1 and len(steps) <= 13
    events = json.loads(pack.files["events.json"])["events"]
    close = [e for e in events if e["kind"] == "close"]
    assert close and all(e["t"] in steps for e in events)
    assert close[0]["width_after"] < close[0]["width_before"]  # the jaw closed on something
    grip_sign = np.sign(demo.actions[:, 3])
    assert grip_sign[close[0]["t"]] > 0 > grip_sign[close[0]["t"] - 1] or grip_sign[close[0]["t"] - 1] == 0
    assert any("heading" in k["selected_by"] for k in body["keyframes"])
    keyframe = body["keyframes"][1]
    assert set(keyframe["state"]["robot0"]) == {"eef_pos", "eef_quat", "gripper_width", "joints"}
    assert set(keyframe["views"]) == {"corner", "topview", "gripperPOV"}
    assert body["intent"] == INTENT and body["units"]["eef_pos"].startswith("metres")


def test_the_pack_says_nothing_of_meaning(pick_place_demos):
    text = " ".join(data.decode() for name, data in full_pack(pick_place_demos).files.items() if name.endswith(".json"))
    for word in ("grasp", "release", "pick", "place", "success", "puck", "goal"):
        assert word not in text.replace(INTENT, "").lower()


def test_state_path_actions_and_strips(pick_place_demos):
    demo = read(pick_place_demos).demos[0]
    pack = full_pack(pick_place_demos)
    path = json.loads(pack.files["state_path.json"])
    assert path["stride"] == 5 and path["t"][:3] == [0, 5, 10] and path["t"][-1] == demo.length - 1
    assert len(path["arms"]["robot0"]["eef_pos"]) == len(path["t"])
    actions = np.load(__import__("io").BytesIO(pack.files["actions.npy"]))
    assert np.array_equal(actions, demo.actions)
    strips = [name for name in pack.files if name.startswith("strips/")]
    assert strips and all(name.endswith(".png") for name in strips)


def test_the_same_demonstration_gives_the_same_bytes_in_two_processes(pick_place_demos):
    first, second = full_pack(pick_place_demos), full_pack(pick_place_demos)
    assert first.archive == second.archive and first.sha256 == second.sha256
    other = subprocess.run([sys.executable, "-m", "server.cli.main", "packs", "build", str(pick_place_demos),
                            "--task", "mw.pick-place", "--json"], capture_output=True, text=True, timeout=120)
    hashes = [p["sha256"] for p in json.loads(other.stdout)]
    assert hashes[0] == first.sha256 and len(set(hashes)) == 3


def test_variants(pick_place_demos):
    demo_file = read(pick_place_demos)
    images = build(demo_file, demo_file.demos[0], intent=INTENT, variant="images")
    body = pack_json(images)
    assert set(body) == {"schema", "builder", "variant", "intent", "cameras", "images", "keyframes"}
    assert all(set(k) == {"t", "views"} for k in body["keyframes"])
    assert not any(name.endswith((".npy",)) or name.startswith("strips/") for name in images.files)
    raw = build(demo_file, demo_file.demos[0], intent=INTENT, variant="raw")
    assert not any(name.endswith(".png") for name in raw.files)
    assert "arrays/robot0_eef_pos.npy" in raw.files and "keyframes" not in pack_json(raw)


def test_states_without_images_are_rendered_by_the_tasks_backend(pick_place_demos, tmp_path):
    states_only = tmp_path / "states.hdf5"
    shutil.copy(pick_place_demos, states_only)
    with h5py.File(states_only, "a") as f:
        for demo in f["data"].values():
            for name in [n for n in demo["obs"] if n.endswith("_image")]:
                del demo["obs"][name]
    with pytest.raises(ValueError, match="no images and no renderer"):
        full_pack(states_only)
    renderer = StateRenderer("metaworld", "pick-place-v3", size=64)
    try:
        pack = full_pack(states_only, renderer=renderer)
    finally:
        renderer.close()
    assert pack_json(pack)["cameras"] == ["corner", "gripperPOV", "topview"]
    assert [k["t"] for k in pack_json(pack)["keyframes"]] == [k["t"] for k in pack_json(full_pack(pick_place_demos))["keyframes"]]


def test_views_are_drawn_in_two_threads_at_once(pick_place_demos):
    """The server distils uploads in its request threads: each keeps its own GL contexts."""
    demo = read(pick_place_demos).demos[0]
    first_drew, both_drew, drawn = threading.Event(), threading.Barrier(2, timeout=60), []

    def draw(second: bool):
        renderer = StateRenderer("metaworld", "pick-place-v3", size=32)
        try:
            if second:
                first_drew.wait(60)  # the first thread now holds the context this model's views would reuse
            renderer.views(demo, [0])
            first_drew.set()
            both_drew.wait()
            drawn.append(renderer.views(demo, [1])[1]["corner"].shape)
        finally:
            renderer.close()

    threads = [threading.Thread(target=draw, args=(second,)) for second in (False, True)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert drawn == [(32, 32, 3)] * 2


def libero_style(source, target):
    """The same demonstrations under LIBERO's key spellings, with LIBERO's attributes."""
    shutil.copy(source, target)
    renames = {"robot0_eef_pos": "ee_pos", "robot0_eef_quat": "ee_ori", "robot0_gripper_qpos": "gripper_states",
               "robot0_joint_pos": "joint_states", "corner_image": "agentview_rgb", "gripperPOV_image": "eye_in_hand_rgb"}
    with h5py.File(target, "a") as f:
        f["data"].attrs["bddl_file_name"] = "/home/user/LIBERO/libero/bddl_files/pick_up_the_puck.bddl"
        for demo in f["data"].values():
            for old, new in renames.items():
                demo["obs"].move(old, new)
            del demo["obs"]["topview_image"]
            demo["obs"]["object"] = np.zeros((demo["actions"].shape[0], 10))  # object poses: never read
            demo.attrs["model_file"] = "<mujoco><include file='/abs/path/assets/scene.xml'/></mujoco>"


def test_libero_spellings_read_the_same_and_leave_out_what_is_not_declared(pick_place_demos, tmp_path):
    libero = tmp_path / "libero.hdf5"
    libero_style(pick_place_demos, libero)
    pack = full_pack(libero)
    ours = full_pack(pick_place_demos)
    assert [k["t"] for k in pack_json(pack)["keyframes"]] == [k["t"] for k in pack_json(ours)["keyframes"]]
    assert pack_json(pack)["cameras"] == ["agentview", "eye_in_hand"]
    text = b" ".join(pack.files[name] for name in pack.files if name.endswith(".json")).decode()
    for leak in ("bddl", "/home", "/abs", ".xml", "object", "LIBERO", "model_file"):
        assert leak not in text


def robosuite_tool_style(source, target):
    """What robosuite's collect_human_demonstrations writes: states and actions, demo_1.., env attrs."""
    with h5py.File(source, "r") as src, h5py.File(target, "w") as dst:
        data = dst.create_group("data")
        data.attrs["env"] = src["data"].attrs["env"]
        data.attrs["env_info"] = json.dumps({"robots": ["Sawyer"]})
        for i, demo in enumerate(src["data"].values(), start=1):
            group = data.create_group(f"demo_{i}")
            group.attrs["model_file"] = "<mujoco/>"
            group.create_dataset("states", data=demo["states"][:])
            group.create_dataset("actions", data=demo["actions"][:])


def test_a_file_with_states_and_actions_only_is_read(pick_place_demos, tmp_path):
    tool = tmp_path / "demo.hdf5"
    robosuite_tool_style(pick_place_demos, tool)
    with pytest.raises(DemoFileError, match="cannot tell the simulator"):
        read(tool)
    demo_file = read(tool, backend="metaworld")
    assert [d.key for d in demo_file.demos] == ["demo_1", "demo_2", "demo_3"] and not demo_file.demos[0].arms
    renderer = StateRenderer("metaworld", "pick-place-v3", size=64)
    try:
        pack = build(demo_file, demo_file.demos[0], intent=INTENT, renderer=renderer)
    finally:
        renderer.close()
    assert [k["t"] for k in pack_json(pack)["keyframes"]][0] == 0 and "events.json" in pack.files
    # each arm's signals are read back from the replayed states: the path the demonstrator observed
    observed = read(pick_place_demos).demos[0].arms["robot0"]
    path = json.loads(pack.files["state_path.json"])
    replayed = np.array(path["arms"]["robot0"]["eef_pos"])
    assert np.abs(replayed - observed.eef_pos[path["t"]]).max() < 0.003
    assert np.abs(np.array(path["arms"]["robot0"]["gripper_width"]) - observed.gripper_width[path["t"]]).max() < 0.003


@pytest.mark.parametrize("content,message", [
    (b"not an hdf5 file at all", "not an HDF5 file"),
    (None, "truncated"),
])
def test_foreign_and_truncated_files_are_refused(pick_place_demos, tmp_path, content, message):
    bad = tmp_path / "bad.hdf5"
    bad.write_bytes(content if content is not None else pick_place_demos.read_bytes()[:50_000])
    with pytest.raises(DemoFileError, match=message):
        read(bad)


def test_an_hdf5_file_without_demonstrations_is_refused(tmp_path):
    empty = tmp_path / "empty.hdf5"
    with h5py.File(empty, "w") as f:
        f.create_group("something_else")
    with pytest.raises(DemoFileError, match="no 'data' group"):
        read(empty)


def tampered(pack, path, change) -> dict[str, bytes]:
    files = dict(pack.files)
    body = json.loads(files[path])
    change(body)
    files[path] = json.dumps(body).encode()
    return files


@pytest.mark.parametrize("path,change,message", [
    ("pack.json", lambda b: b["keyframes"][0]["state"]["robot0"].__setitem__("object_pos", [0.1, 0.6, 0.0]),
     "object_pos"),
    ("pack.json", lambda b: b.__setitem__("object_poses", {"puck": [0.1, 0.6, 0.02]}), "object_poses"),
    ("pack.json", lambda b: b.__setitem__("intent", "see /home/user/metaworld/assets/sawyer_xyz/pick_place.xml"),
     "looks like a file path"),
    ("pack.json", lambda b: b["keyframes"][0]["views"].__setitem__("corner", "../../etc/passwd"), "file path"),
    ("events.json", lambda b: b["events"][0].__setitem__("kind", "grasp"), "kind"),
    ("state_path.json", lambda b: b.__setitem__("sim_state", [1, 2, 3]), "sim_state"),
])
def test_the_validator_rejects_injected_fields_and_paths(pick_place_demos, path, change, message):
    pack = full_pack(pick_place_demos)
    validate(pack.files)
    with pytest.raises(InvalidPack, match=message):
        validate(tampered(pack, path, change))


def test_the_validator_rejects_undeclared_files(pick_place_demos):
    pack = full_pack(pick_place_demos)
    with pytest.raises(InvalidPack, match="not part of a full pack"):
        validate({**pack.files, "model.xml": b"<mujoco/>"})
