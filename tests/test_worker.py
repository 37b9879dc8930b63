"""The worker loop against a real database: it runs claimed episodes through its jail, records each
result once, and refuses sealed episodes when its jail is weaker than the configured minimum."""

import os
import threading

import pytest

from core.database import transaction
from server.programs.service import submit
from core import queue
from core.models.runs import Episode, EpisodeState, Run
from server.runs.service import create_dev_run
from tests.conftest import PICK_PLACE_CELL
from tests.test_queue import ADMIN
from sandbox.policy import ONE_THREAD
from worker.executors import worker_environment
from worker.main import WorkerLoop, pin_threads

ESCAPE = "import numpy as np\n\ndef run(api):\n    np.lib.npyio.os.open('/etc/passwd', 0)\n"
ORDINARY = "def run(api):\n    print(round(api.gripper()['width'], 2))\n"


@pytest.fixture
def worker(settings, runner):
    loop = WorkerLoop(settings, name="test-worker")
    loop.runner = runner  # the session's zygote: the worker's own would behave the same, slower to start
    queue.register_worker(loop.factory, loop.owner, 1, {})
    return loop


def queue_run(sessions, source, seeds, kind="dev") -> int:
    with transaction(sessions) as session:
        version, _ = submit(session, ADMIN, PICK_PLACE_CELL, source)
        if kind == "dev":
            return create_dev_run(session, ADMIN, version.id, seeds).id
        # sealed runs are the coordinator's; a row made by hand is all the worker sees of one
        run = Run(cell_id=PICK_PLACE_CELL, version_id=version.id, kind=kind, seeds=seeds,
                  episodes=[Episode(seed=s) for s in seeds])
        session.add(run)
        session.flush()
        return run.id


def drain(worker) -> int:
    done = 0
    while (job := queue.claim(worker.factory, worker.owner, 30)) is not None:
        worker.execute(job)
        done += 1
    return done


def episodes(sessions, run_id) -> list[Episode]:
    with sessions() as session:
        return list(session.get(Run, run_id).episodes)


def test_an_escape_then_an_ordinary_episode(worker, sessions):
    escape_run = queue_run(sessions, ESCAPE, [51])
    ordinary_run = queue_run(sessions, ORDINARY, [51, 52])
    assert drain(worker) == 3
    (escape,) = episodes(sessions, escape_run)
    assert (escape.state, escape.exit_reason, escape.success) == (EpisodeState.DONE, "jail_violation", False)
    assert [(e.exit_reason, e.output) for e in episodes(sessions, ordinary_run)] == [("returned", "0.09\n")] * 2
    assert "seccomp" in escape.environment["jail"]


def test_a_sealed_episode_is_refused_under_a_weaker_jail(worker, sessions):
    worker.settings = worker.settings.model_copy(update={"jail_minimum": ["seccomp", "gvisor"]})
    run_id = queue_run(sessions, ORDINARY, [1], kind="sealed")
    dev_id = queue_run(sessions, ORDINARY, [51])
    drain(worker)
    (sealed,) = episodes(sessions, run_id)
    assert sealed.state == EpisodeState.FAILED and sealed.exit_reason == "infrastructure"
    assert "lacks gvisor" in sealed.error and sealed.output is None
    assert episodes(sessions, dev_id)[0].exit_reason == "returned"  # development runs record their profile


def test_an_admin_can_accept_a_weaker_jail_explicitly(worker, sessions):
    worker.settings = worker.settings.model_copy(update={"jail_minimum": ["gvisor"], "jail_allow_weaker": True})
    run_id = queue_run(sessions, ORDINARY, [1], kind="sealed")
    drain(worker)
    (sealed,) = episodes(sessions, run_id)
    assert sealed.exit_reason == "returned" and "gvisor" not in sealed.environment["jail"]


def test_a_worker_declares_and_claims_exactly_the_job_kinds_it_runs(sessions):
    from core import jobs
    from core.models.jobs import JobKind
    from worker.main import JOB_KINDS

    assert set(JOB_KINDS) == set(JobKind.ALL)  # every kind the queue knows has a runner in the worker
    with transaction(sessions) as session:
        queued = jobs.enqueue(session, JobKind.START_FRAMES, {"frames": []}, requires="metaworld").id
    assert jobs.claim_job(sessions, "w-analysis-only", 30, backends={"metaworld": {}}, kinds=["analysis"]) is None
    claimed = jobs.claim_job(sessions, "w", 30, backends={"metaworld": {"metaworld": "3.1.1"}}, kinds=JOB_KINDS)
    assert claimed.id == queued
    assert jobs.record_job_result(sessions, claimed, {"rendered": []})
    with sessions() as session:
        from core.models.jobs import Job

        worker = session.get(Job, queued).result["worker"]
    assert worker == {"name": "w", "backends": {"metaworld": {"metaworld": "3.1.1"}}}


def test_one_worker_per_backend_records_demonstrations_at_a_time(sessions):
    from core import jobs
    from core.models.jobs import JobKind

    with transaction(sessions) as session:
        ids = [jobs.enqueue(session, JobKind.RECORD, {"count": 3}, requires=backend).id
               for backend in ("metaworld", "metaworld", "robosuite")]
        analysis = jobs.enqueue(session, JobKind.ANALYSIS, {}).id
    first = jobs.claim_job(sessions, "w1", 30)
    assert first.id == ids[0]
    # a second worker skips the other Meta-World recording, takes robosuite's, then the analysis run
    assert [jobs.claim_job(sessions, f"w{i}", 30).id for i in (2, 3)] == [ids[2], analysis]
    assert jobs.claim_job(sessions, "w4", 30) is None
    jobs.record_job_result(sessions, first, {})
    assert jobs.claim_job(sessions, "w4", 30).id == ids[1]  # once the first is done, the next one


def test_a_pinned_worker_has_every_thread_on_its_cpu_and_one_thread_for_numerics(settings):
    """A worker owns one CPU: threads started before it pinned itself (a BLAS pool starts at import) are
    moved there too, and the workers an executor starts get numerical libraries on one thread."""
    before = os.sched_getaffinity(0)
    started, stop, seen = threading.Event(), threading.Event(), {}

    def early_thread():
        seen["tid"] = threading.get_native_id()
        started.set()
        stop.wait()

    thread = threading.Thread(target=early_thread)
    thread.start()
    started.wait()
    try:
        assert os.sched_getaffinity(seen["tid"]) == before
        pin_threads(0)
        assert os.sched_getaffinity(seen["tid"]) == os.sched_getaffinity(0) == {0}
    finally:
        stop.set()
        thread.join()
        for task in os.listdir("/proc/self/task"):
            os.sched_setaffinity(int(task), before)
    environment = worker_environment(settings)
    assert all(environment[name] == os.environ.get(name, "1") for name in ONE_THREAD)
