"""Demonstrations written by robosuite's own collection tools (DataCollectionWrapper, then
gather_demonstrations_as_hdf5, as scripts/collect_human_demonstrations.py does): flat states, actions
and each demo's MJCF, nothing else. The distiller replays the states on the task's backend to draw the
views and to read back each arm's signals, so the pack holds the same kinds of evidence as one built
from a file with observations."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest
import robosuite
from robosuite.controllers import load_composite_controller_config
from robosuite.scripts.collect_human_demonstrations import gather_demonstrations_as_hdf5
from robosuite.wrappers import DataCollectionWrapper

from tests.conftest import auth

# what collect_human_demonstrations makes its env with, and writes as env_info: the Panda's default
# controller (OSC_POSE taking deltas in the base frame, scaled to 5 cm and 0.5 rad)
CONFIG = {"env_name": "Lift", "robots": ["Panda"],
          "controller_configs": load_composite_controller_config(controller=None, robot="Panda")}
EPISODES = 2
GAIN = 10.0  # proportional gain of the scripted operator, in action units per metre


class Operator:
    """A scripted stand-in for the person at the keyboard: above the cube, down, close, lift."""

    def __init__(self, env):
        self.env = env
        self.obs = env.reset()
        self.eef_world = [self.obs["robot0_eef_pos"].copy()]  # what robosuite observed before each action
        self.width = [self._width()]

    def _width(self) -> float:
        q = self.obs["robot0_gripper_qpos"]
        return float(q[0] - q[1])

    def step(self, action) -> None:
        self.obs, *_ = self.env.step(np.asarray(action, dtype=float))
        self.eef_world.append(self.obs["robot0_eef_pos"].copy())
        self.width.append(self._width())

    def go(self, target, grip: float, tolerance: float, limit: int = 80) -> None:
        for _ in range(limit):
            error = target - self.obs["robot0_eef_pos"]
            if np.linalg.norm(error) < tolerance:
                return
            self.step(np.concatenate([np.clip(error * GAIN, -1, 1), [0, 0, 0], [grip]]))

    def lift_the_cube(self) -> None:
        cube = self.obs["cube_pos"].copy()
        self.go(cube + [0, 0, 0.06], -1, 0.01)
        self.go(cube, -1, 0.005)
        for _ in range(12):
            self.step([0, 0, 0, 0, 0, 0, 1])
        self.go(cube + [0, 0, 0.2], 1, 0.01)


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """demo.hdf5 as robosuite's tools write it, with what robosuite itself observed per step."""
    raw, out = tmp_path_factory.mktemp("raw"), tmp_path_factory.mktemp("collected")
    env = DataCollectionWrapper(robosuite.make(**CONFIG, has_renderer=False, has_offscreen_renderer=False,
                                               use_camera_obs=False, ignore_done=True, control_freq=20), str(raw))
    observed = []
    base = None
    for _ in range(EPISODES):
        operator = Operator(env)
        operator.lift_the_cube()
        assert env.env._check_success()
        base = env.env.sim.data.get_body_xpos("robot0_base").copy()
        # gather drops the state after the last action: states[t] is the state action t was taken in
        observed.append({"eef_world": np.array(operator.eef_world[:-1]), "width": np.array(operator.width[:-1])})
    env.close()
    gather_demonstrations_as_hdf5(str(raw), str(out), json.dumps(CONFIG))
    return {"path": out / "demo.hdf5", "observed": observed, "base": base}


def build_packs(path, *extra) -> list[dict]:
    done = subprocess.run([sys.executable, "-m", "server.cli.main", "packs", "build", str(path), "--task", "rs.lift",
                           "--json", *extra], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_packs_from_robosuite_tools_are_deterministic_across_processes(collected, tmp_path):
    first = build_packs(collected["path"], "--out", str(tmp_path))
    again = build_packs(collected["path"])
    assert [p["demo"] for p in first] == ["demo_1", "demo_2"]
    assert [p["sha256"] for p in first] == [p["sha256"] for p in again]
    raw = build_packs(collected["path"], "--variant", "raw")
    assert {p["sha256"] for p in raw}.isdisjoint(p["sha256"] for p in first)


@pytest.fixture(scope="module")
def full_packs(collected, tmp_path_factory) -> list[dict[str, bytes]]:
    out = tmp_path_factory.mktemp("packs")
    built = build_packs(collected["path"], "--out", str(out))
    packs = []
    for entry in built:
        with zipfile.ZipFile(out / f"{entry['sha256']}.zip") as archive:
            packs.append({name: archive.read(name) for name in archive.namelist()})
    return packs


def test_the_replayed_end_effector_path_is_what_robosuite_observed(collected, full_packs):
    episodes = collected["observed"]  # gather writes the episodes in os.listdir order: pair them by path
    for pack in full_packs:
        path = json.loads(pack["state_path.json"])
        replayed = np.array(path["arms"]["robot0"]["eef_pos"]) + collected["base"]  # Lift's base is unrotated
        widths = np.array(path["arms"]["robot0"]["gripper_width"])
        candidates = [e for e in episodes if len(e["eef_world"]) == path["t"][-1] + 1]
        errors = [np.abs(replayed - e["eef_world"][path["t"]]).max() for e in candidates]
        observed = candidates[int(np.argmin(errors))]
        assert path["t"][:3] == [0, 5, 10]
        assert min(errors) < 0.003  # robosuite observes one physics substep behind
        assert np.abs(widths - observed["width"][path["t"]]).max() < 0.003


def test_the_packs_actions_replayed_through_act_reproduce_what_robosuite_observed(collected, full_packs):
    """robosuite's delta commands, expressed as the absolute act() poses that its controller formed from
    them, drive our backend from the same state along the same path."""
    from worker.backends.robosuite import RobosuiteBackend
    from worker.distill.reader import read

    demo = read(collected["path"], backend="robosuite").demos[0]
    pack = next(p for p in full_packs if json.loads(p["state_path.json"])["t"][-1] == demo.length - 1)
    actions = np.load(io.BytesIO(pack["actions.npy"]))
    assert "converted from the file's OSC_POSE delta commands (base frame)" in json.loads(pack["pack.json"])["actions"]["meaning"]
    path = json.loads(pack["state_path.json"])
    backend = RobosuiteBackend("Lift", 0, horizon=demo.length + 5, cameras=[], scene={})
    try:
        backend.load_state(demo.states[0], demo.model_file)
        reached = [backend.eef()["pos"]]
        for row in actions[:-1]:
            backend.act(row.tolist())
            reached.append(backend.eef()["pos"])
    finally:
        backend.close()
    error = np.linalg.norm(np.array(reached)[path["t"]] - np.array(path["arms"]["robot0"]["eef_pos"]), axis=1)
    print(f"robosuite tools (delta, base frame) replay path error: {1000 * error.max():.3f} mm")
    assert error.max() < 0.005


def test_the_pack_holds_the_close_its_views_and_the_keyframe_states(full_packs):
    for pack in full_packs:
        events = json.loads(pack["events.json"])["events"]
        assert [e["kind"] for e in events] == ["close"]
        assert min(events[0]["width_signal"]) < events[0]["width_before"] - 0.01  # the jaw closed on the cube
        body = json.loads(pack["pack.json"])
        assert body["cameras"] == ["agentview", "robot0_eye_in_hand"]
        by_step = {k["t"]: k for k in body["keyframes"]}
        assert events[0]["t"] in by_step and "gripper" in by_step[events[0]["t"]]["selected_by"]
        assert all(set(k["state"]["robot0"]) == {"eef_pos", "eef_quat", "gripper_width", "joints"}
                   for k in body["keyframes"])
        assert all(pack[view].startswith(b"\x89PNG") for k in body["keyframes"] for view in k["views"].values())
        text = b" ".join(data for name, data in pack.items() if name.endswith(".json")).decode()
        assert "mujoco" not in text and "/" + "tmp" not in text and "cube_pos" not in text


def test_an_admin_uploads_a_robosuite_tools_file_and_the_cells_get_its_packs(client, keys, collected, job_done):
    response = client.post("/api/v1/tasks/rs.lift/demonstrations", content=collected["path"].read_bytes(),
                           headers={**auth(keys["admin"]), "content-type": "application/x-hdf5"})
    job = job_done(response, keys["admin"])
    assert job["state"] == "done", job
    assert [d["demo_key"] for d in job["result"]["demonstrations"]] == ["demo_1", "demo_2"]
    assert not any(d["has_images"] for d in job["result"]["demonstrations"])
    packs = client.get("/api/v1/cells/rs.lift.stock.k3/packs", headers=auth(keys["admin"])).json()
    assert len(packs) == 2 and {p["variant"] for p in packs} == {"full"}
    archive = client.get(f"/api/v1/cells/rs.lift.stock.k3/packs/{packs[0]['sha256']}", headers=auth(keys["admin"]))
    assert archive.status_code == 200
    with zipfile.ZipFile(io.BytesIO(archive.content)) as z:
        assert {"state_path.json", "events.json", "actions.npy"} <= set(z.namelist())
