"""The Ray executor against a local Ray cluster: Ray only executes; the database decides. Killing an
actor mid-run loses nothing and doubles nothing."""

from __future__ import annotations

import time

import pytest

ray = pytest.importorskip("ray", reason="the ray extra is not installed")

from core.database import transaction  # noqa: E402
from server.programs.service import submit  # noqa: E402
from core.models.runs import EpisodeState, Run  # noqa: E402
from server.runs.service import create_dev_run  # noqa: E402
from tests.conftest import PICK_PLACE_CELL  # noqa: E402
from tests.test_queue import ADMIN  # noqa: E402
from worker.executors import RayExecutor  # noqa: E402

SLOW = "import time\n\ndef run(api):\n    time.sleep(0.3)\n    print(api.gripper()['width'] > 0)\n"


@pytest.fixture
def ray_cluster(settings):
    if settings.resolved_database_url().startswith("postgresql"):
        pytest.skip("one database is enough for the Ray path")
    executor = RayExecutor(settings.model_copy(update={"lease_seconds": 3.0, "poll_seconds": 0.05}), 2)
    yield executor
    executor.shutdown()


def wait_for(sessions, run_id, timeout=180):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with sessions() as session:
            run = session.get(Run, run_id)
            if run.finished_at:
                return list(run.episodes)
        time.sleep(0.3)
    raise AssertionError("the run did not finish on Ray")


def test_a_run_executes_on_ray_and_survives_a_killed_actor(ray_cluster, sessions):
    with transaction(sessions) as session:
        version, _ = submit(session, ADMIN, PICK_PLACE_CELL, SLOW)
        run_id = create_dev_run(session, ADMIN, version.id, "51-60").id
    ray_cluster.start()
    time.sleep(4)  # some episodes under way
    ray.kill(ray_cluster.actors[0], no_restart=False)  # Ray restarts it; its lease expires and is retried
    episodes = wait_for(sessions, run_id)
    assert [e.seed for e in episodes] == list(range(51, 61))
    assert all(e.state == EpisodeState.DONE and e.output == "True\n" for e in episodes)
    assert {e.environment["jail"][-1] for e in episodes} == {"seccomp"}
