"""The episode queue: leases, fencing by attempt, exactly-once results, reaping, concurrent claimers."""

import threading
from datetime import timedelta

from sqlalchemy import select, update

from server.auth.service import Principal
from core.database import transaction, utcnow
from server.programs.service import submit
from core import queue
from core.models.runs import Episode, EpisodeState, Run
from server.runs.service import create_dev_run
from tests.conftest import PICK_PLACE_CELL

ADMIN = Principal(key_id=None, role="admin", cell_ids=frozenset())
RESULT = {"success": True, "exit_reason": "success", "steps": 10, "sim_time": 0.1, "wall_time": 1.0,
          "calls": {}, "error": None, "output": "", "trace": [], "environment": {}, "timing": {}}


def make_run(sessions, seeds) -> int:
    with transaction(sessions) as session:
        version, _ = submit(session, ADMIN, PICK_PLACE_CELL, "def run(api):\n    pass\n")
        return create_dev_run(session, ADMIN, version.id, seeds).id


def episode(sessions, episode_id) -> Episode:
    with sessions() as session:
        return session.get(Episode, episode_id)


def run_finished(sessions, run_id) -> bool:
    with sessions() as session:
        return session.get(Run, run_id).finished_at is not None


def expire(sessions, episode_id) -> None:
    with transaction(sessions) as session:
        session.execute(update(Episode).where(Episode.id == episode_id)
                        .values(lease_expires_at=utcnow() - timedelta(seconds=1)))


def test_claim_carries_the_program_and_world(sessions):
    make_run(sessions, [51])
    job = queue.claim(sessions, "w1", 30)
    assert (job.seed, job.attempt, job.backend, job.env_name, job.horizon) == (51, 1, "metaworld", "pick-place-v3", 500)
    assert job.source.startswith("def run") and len(job.sha256) == 64
    assert queue.claim(sessions, "w2", 30) is None
    assert episode(sessions, job.episode_id).state == EpisodeState.LEASED


def test_result_is_written_once_and_closes_the_run(sessions):
    run_id = make_run(sessions, [51, 52])
    first, second = queue.claim(sessions, "w1", 30), queue.claim(sessions, "w1", 30)
    assert queue.record_result(sessions, first, RESULT)
    assert not queue.record_result(sessions, first, {**RESULT, "success": False})  # a second write is refused
    assert episode(sessions, first.episode_id).success is True
    assert not run_finished(sessions, run_id)
    assert queue.record_result(sessions, second, RESULT)
    assert run_finished(sessions, run_id)


def test_a_stale_attempt_cannot_write_after_its_lease_was_taken_over(sessions):
    make_run(sessions, [51])
    stale = queue.claim(sessions, "slow", 30)
    expire(sessions, stale.episode_id)
    assert queue.reap_expired(sessions, max_attempts=3) == 1
    fresh = queue.claim(sessions, "fast", 30)
    assert fresh.attempt == stale.attempt + 1
    assert not queue.renew(sessions, stale, 30)
    assert not queue.record_result(sessions, stale, {**RESULT, "success": False})
    assert queue.record_result(sessions, fresh, RESULT)
    row = episode(sessions, fresh.episode_id)
    assert row.success is True and row.attempt == 2 and len(row.infra_errors) == 1
    assert "lease expired" in row.infra_errors[0]["error"]


def test_infrastructure_failures_retry_then_fail_as_infrastructure(sessions):
    run_id = make_run(sessions, [51])
    for attempt in (1, 2, 3):
        job = queue.claim(sessions, "w", 30)
        assert job.attempt == attempt
        assert queue.record_infra_failure(sessions, job, "simulator exploded", max_attempts=3)
    row = episode(sessions, job.episode_id)
    assert row.state == EpisodeState.FAILED and row.exit_reason == "infrastructure" and row.success is None
    assert len(row.infra_errors) == 3
    assert queue.claim(sessions, "w", 30) is None
    assert run_finished(sessions, run_id)


def test_release_hands_an_episode_back_without_counting_a_failure(sessions):
    make_run(sessions, [51])
    job = queue.claim(sessions, "w", 30)
    queue.release(sessions, job)
    again = queue.claim(sessions, "w", 30)
    assert again.episode_id == job.episode_id and episode(sessions, job.episode_id).infra_errors == []


def test_concurrent_claimers_never_share_an_episode(sessions):
    seeds = list(range(51, 66))
    run_id = make_run(sessions, seeds)
    claimed, errors = [], []

    def claimer(name):
        try:
            while (job := queue.claim(sessions, name, 30)) is not None:
                claimed.append(job.episode_id)
                assert queue.record_result(sessions, job, RESULT)
        except Exception as exc:  # surfaced below
            errors.append(exc)

    threads = [threading.Thread(target=claimer, args=(f"w{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert sorted(claimed) == sorted(set(claimed)) and len(claimed) == len(seeds)
    with sessions() as session:
        states = session.scalars(select(Episode.state).where(Episode.run_id == run_id)).all()
    assert states == [EpisodeState.DONE] * len(seeds)
    assert run_finished(sessions, run_id)


def test_renew_extends_the_lease(sessions):
    make_run(sessions, [51])
    job = queue.claim(sessions, "w", 1)
    before = episode(sessions, job.episode_id).lease_expires_at
    assert queue.renew(sessions, job, 60)
    assert episode(sessions, job.episode_id).lease_expires_at > before
