"""The rig's cells in the catalog run on the simulated rig: each task's reference program (examples/rig/)
goes through a real worker's episode runner, jailed, against trossen-arm-sim controllers, with the spec the
queue would give a rig worker. Skipped, saying why, where the simulated controllers cannot start."""

from __future__ import annotations

import hashlib

import pytest

pytest.importorskip("trossen_arm", reason="the rig extra is not installed (pip install -e '.[rig]')")

from server.catalog import builtin  # noqa: E402
from tests.conftest import EXAMPLES  # noqa: E402
from worker.rig import config as rig_config  # noqa: E402
from tests.test_rig_backend import sim_rig  # noqa: E402,F401  (the simulated rig, started once per module)


def test_the_rig_suite_is_human_judged_with_a_band_of_ten():
    cells = [c for c in builtin.cells() if c.task_id.startswith("rig.")]
    assert {c.task_id for c in cells} == {"rig.cube-handover", "rig.cup-inversion"}
    assert {c.sealed_band for c in cells} == {(1, 10)} and all(c.axis == "stock" for c in cells)
    task = builtin.task_by_id("rig.cube-handover")
    assert task.judge == "human" and builtin.backend_of(task) == "rig" and not task.scripted_demos
    assert "oracle" not in builtin.task_notes(task) and "model server" in builtin.task_notes(task)


@pytest.mark.parametrize("task_id, example", [("rig.cube-handover", "cube_handover.py"),
                                               ("rig.cup-inversion", "cup_inversion.py")])
def test_a_reference_program_runs_on_the_simulated_rig(sim_rig, runner, monkeypatch, task_id, example):
    from worker.episode import EpisodeSpec

    monkeypatch.setenv(rig_config.ENV_VAR, str(sim_rig.config_path))
    monkeypatch.delenv("ENCORE_PERCEPTION_URL", raising=False)
    task = builtin.task_by_id(task_id)
    (cell,) = [c for c in builtin.cells() if c.task_id == task_id and c.arm == "k0"]
    source = (EXAMPLES / "rig" / example).read_text()
    assert source.startswith(f"# cell: {cell.id}\n")
    spec = EpisodeSpec(backend=builtin.backend_of(task), env_name=task.env_name, seed=cell.dev_band[0],
                       horizon=task.horizon, cameras=task.cameras, source=source,
                       sha256=hashlib.sha256(source.encode()).hexdigest(), budgets=cell.budgets, scene=cell.scene,
                       objects=task.objects)
    result = runner.run(spec)
    assert result.exit_reason == "returned", (result.error, result.output)
    assert result.success is None  # a person judges the rig's episodes
    logged = [t for t in result.trace if t["call"] == "log"]
    assert any("sam3 unavailable" in t["args"]["message"] for t in logged)
    motions = [t for t in result.trace if t["call"] in ("move", "grip")]
    assert len(motions) >= 8 and not any("error" in t for t in motions), motions
    assert set(result.environment["initial_state"]["frames"]) == set(task.cameras)


def test_develop_then_run_a_human_judged_trial_on_the_simulated_rig_through_a_rig_worker(
        sim_rig, runner, monkeypatch, client, settings, sessions):
    """The whole path as an operator and a judge meet it: a rig worker (one whose environment names the rig)
    claims a development episode of the cell, then each confirmed trial, recording its initial state; the
    judge's verdict releases the band."""
    from core import queue
    from core.blobs import FRAMES, FRAME_SUFFIX, BlobStore
    from core.database import transaction
    from server.auth.service import create_key
    from tests.conftest import auth
    from worker.main import WorkerLoop, capabilities

    monkeypatch.setenv(rig_config.ENV_VAR, str(sim_rig.config_path))
    cell = "rig.cube-handover.stock.k0"
    with transaction(sessions) as session:
        admin, agent, judge = (create_key(session, role, cells)[1]
                               for role, cells in (("admin", []), ("agent", [cell]), ("judge", [cell])))
    loop = WorkerLoop(settings, name="rig-worker")
    monkeypatch.setattr(runner, "media", BlobStore(settings.data_dir))  # the session's zygote, this test's store
    loop.runner, loop.capabilities = runner, capabilities()
    assert "rig" in loop.capabilities
    queue.register_worker(loop.factory, loop.owner, 1, {})
    source = (EXAMPLES / "rig" / "cube_handover.py").read_text()
    version = client.post(f"/api/v1/cells/{cell}/versions", json={"source": source}, headers=auth(agent)).json()
    run = client.post(f"/api/v1/versions/{version['id']}/runs", json={"seeds": [51]}, headers=auth(agent)).json()
    assert loop.step()
    episode = client.get(f"/api/v1/runs/{run['id']}/episodes/51", headers=auth(admin)).json()
    assert episode["exit_reason"] == "returned" and episode["success"] is None, episode["error"]
    assert client.post(f"/api/v1/versions/{version['id']}/freeze", headers=auth(agent)).status_code == 200
    sealed = client.post(f"/api/v1/cells/{cell}/seal", headers=auth(admin)).json()
    assert not loop.step()  # every trial is held until its operator confirms it
    assert client.post(f"/api/v1/cells/{cell}/trials/1/confirm", headers=auth(judge)).status_code == 200
    assert loop.step()
    with sessions() as session:
        from core.models.runs import Episode

        recorded = session.query(Episode).filter_by(run_id=sealed["id"], seed=1).one()
        state = recorded.environment["initial_state"]
        assert recorded.state == "done" and recorded.success is None
    assert set(state["frames"]) == set(builtin.task_by_id("rig.cube-handover").cameras)
    store = BlobStore(settings.data_dir)
    assert all(store.path(FRAMES, frame["frame"], FRAME_SUFFIX).exists() for frame in state["frames"].values())
    assert set(state["arms"]) == {"robot0", "robot1"} and len(state["arms"]["robot0"]["joints"]) == 6
    verdict = client.post(f"/api/v1/cells/{cell}/trials/1/judgment", json={"success": True}, headers=auth(judge))
    assert verdict.status_code == 200 and verdict.json()["judged"] == 1 and verdict.json()["next"] == 2
    loop.close = lambda: None  # the runner is the test session's
