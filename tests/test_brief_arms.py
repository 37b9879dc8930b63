"""The brief states each arm's reach, joint and jaw limits, what act()'s numbers mean and when move() stops,
as the backend's workers declare them from their descriptors (`limits`): the server imports no backend.
The declared numbers are checked against the simulators themselves."""

import mujoco
import numpy as np
import pytest

from core import queue
from worker.backends import available, descriptor, make_backend
from worker.main import arm_facts
from tests.conftest import auth

API = "/api/v1"


def brief(client, key, cell) -> str:
    return client.get(f"{API}/cells/{cell}/brief", headers=auth(key)).json()["text"]


def test_until_a_worker_declares_the_arms_the_brief_says_so(client, keys):
    assert "No worker with this task's backend has registered yet" in brief(client, keys["admin"],
                                                                           "mw.door-open.stock.k0")


def test_the_brief_states_what_the_backends_workers_declare(client, keys, sessions):
    queue.register_worker(sessions, "w-main", 1, {"arms": arm_facts()})
    door = brief(client, keys["admin"], "mw.door-open.stock.k0")
    assert "act(): act([dx, dy, dz, grip]) is relative" in door
    assert "y 0.40..1.00" in door and "right_j1 -3.8..-0.5" in door and "from 0.024 m" in door
    assert "move(): move() stops at the target" in door and "less than 1 mm" in door
    handover = brief(client, keys["admin"], "rs.two-arm-handover.stock.k0")
    assert "act(): act(action) is absolute" in handover and "robot0's base frame" in handover
    assert "robot1's base sits at (0, 1.20, 0)" in handover and "to 0.08 m (open)" in handover
    assert "robot1's base" not in brief(client, keys["admin"], "rs.lift.stock.k0")  # a task's own facts only


def joint_ranges(model, prefix: str) -> dict:
    return {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j).removeprefix(prefix): model.jnt_range[j].tolist()
            for j in range(model.njnt)
            if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or "").startswith(prefix)}


@pytest.mark.parametrize("backend_name, env_name, prefix", [("metaworld", "door-open-v3", ""),
                                                            ("robosuite", "TwoArmHandover", "robot1_")])
def test_the_declared_limits_are_the_simulators(backend_name, env_name, prefix):
    if backend_name not in available():
        pytest.skip(f"the {backend_name} backend is not installed here")
    declared = descriptor(backend_name).limits_for(env_name)
    backend = make_backend(backend_name, env_name, 51, horizon=200, cameras=[], scene={})
    try:
        actual = joint_ranges(backend.model, prefix)
        for joint, (low, high) in declared["joints_rad"].items():
            assert actual[joint] == pytest.approx([low, high], abs=0.01), joint
        arm = 1 if prefix else 0
        closed, opened = declared["jaw_m"]
        assert backend.grip(1.0, arm) == pytest.approx(opened, abs=0.003)
        assert backend.grip(0.0, arm) == pytest.approx(closed, abs=0.004)
        if backend_name == "metaworld":  # the hand's target stops at the mocap box's edge
            assert np.allclose(backend.env.mocap_low, [-0.5, 0.4, 0.05]) and np.allclose(backend.env.mocap_high,
                                                                                          [0.5, 1.0, 0.5])
        else:  # robot1's base where the brief puts it, in robot0's base frame
            base = backend.data.body("robot1_base").xpos - backend.data.body("robot0_base").xpos
            assert np.allclose(base, [0.0, 1.2, 0.0], atol=0.005)
    finally:
        backend.close()
