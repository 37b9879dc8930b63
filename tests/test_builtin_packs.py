"""A fresh deployment's built-in packs: `encore serve` queues a record job per built-in task whose cells
draw on demonstrations; a worker with the task's backend records the scripted demonstrations and ingests
them. Until then the cell's brief says its packs are being built, its archive is a 409, not an empty zip,
and its development episodes stay queued. The same builder and seeds give the same pack hashes."""

import hashlib

from sqlalchemy import select

from core import queue
from core.database import transaction
from core.models.jobs import Job, JobKind
from server.auth.service import Principal
from server.catalog import builtin
from server.packs.service import enqueue_builtin_recordings
from server.programs.service import submit
from server.runs.service import create_dev_run
from tests.conftest import auth

API = "/api/v1"
ADMIN = Principal(key_id=None, role="admin", cell_ids=frozenset())
K3 = "mw.pick-place.stock.k3"


def queue_recordings(sessions, only=None) -> list[int]:
    with transaction(sessions) as session:
        return [job.id for job in enqueue_builtin_recordings(session, only)]


def dev_run(sessions, cell: str) -> int:
    with transaction(sessions) as session:
        version, _ = submit(session, ADMIN, cell, "def run(api):\n    pass\n")
        return create_dev_run(session, ADMIN, version.id, [51]).id


def test_every_task_whose_cells_draw_on_demonstrations_gets_one_record_job_once(sessions):
    queued = queue_recordings(sessions)
    drawing = {t for c in builtin.cells() for t in c.demo_tasks}
    teleoperated = {t for t in drawing if not builtin.task_by_id(t).scripted_demos}
    assert "rig.cube-handover" in teleoperated  # the rig's: recorded by people on the hardware, then uploaded
    with sessions() as session:
        rows = list(session.scalars(select(Job).where(Job.id.in_(queued))))
    assert sorted(j.task_id for j in rows) == sorted(drawing - teleoperated)
    assert {j.kind for j in rows} == {JobKind.RECORD}
    assert {j.task_id: j.requires for j in rows}["mw.door-open"] == "metaworld"
    libero = [j for j in rows if j.task_id.startswith("lp.")]
    assert libero and {j.requires for j in libero} == {"libero"}  # recorded by LIBERO workers only
    assert queue_recordings(sessions) == []  # pending: not queued twice


def test_two_servers_starting_at_once_queue_each_task_once(sessions):
    import threading

    results, start = [], threading.Barrier(2)

    def start_server():
        start.wait()
        results.append(queue_recordings(sessions))

    threads = [threading.Thread(target=start_server) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert min(len(r) for r in results) == 0 and max(len(r) for r in results) > 0
    with sessions() as session:
        tasks = list(session.scalars(select(Job.task_id).where(Job.kind == JobKind.RECORD)))
    assert len(tasks) == len(set(tasks))


def test_while_its_packs_are_built_a_cell_says_so_and_waits(client, keys, sessions):
    queue_recordings(sessions, {"mw.pick-place"})
    admin = auth(keys["admin"])
    text = client.get(f"{API}/cells/{K3}/brief", headers=admin).json()["text"]
    assert "still being built" in text and "no demonstrations" not in text
    archive = client.get(f"{API}/cells/{K3}/packs.zip", headers=admin)
    assert archive.status_code == 409 and "being built" in archive.json()["detail"]
    assert client.get(f"{API}/cells/mw.pick-place.stock.k0/packs.zip", headers=admin).status_code == 404
    waiting = dev_run(sessions, K3)
    assert queue.claim(sessions, "w", 30) is None  # the k3 cell's episode waits for its packs
    k0 = dev_run(sessions, "mw.pick-place.stock.k0")
    claimed = queue.claim(sessions, "w", 30)
    assert claimed is not None and claimed.run_id == k0  # a k0 cell draws on nothing and never waits
    assert waiting != k0


def test_the_dashboard_lists_each_tasks_record_job(client, keys, sessions):
    from tests.test_dashboard import cookie

    queue_recordings(sessions, {"mw.pick-place", "lp.spatial.0"})
    page = client.get("/workers", headers=cookie(keys["admin"])).text
    assert "Built-in packs" in page and "0 of 2 tasks ready" in page and "waiting for a libero worker" in page
    cell = client.get(f"/cells/{K3}", headers=cookie(keys["admin"])).text
    assert "Its packs are being built" in cell


def test_packs_download_of_a_cell_whose_packs_are_being_built_writes_nothing_and_fails(settings, sessions, keys,
                                                                                         tmp_path, capsys):
    from server.app import create_app
    from server.cli.main import main
    from tests.live import serve_in_thread

    queue_recordings(sessions, {"mw.pick-place"})
    out = tmp_path / "packs.zip"
    with serve_in_thread(create_app(settings, sessions)) as url:
        assert main(["packs", "download", K3, "-o", str(out), "--url", url, "--key", keys["admin"]]) == 1
    assert not out.exists() and "still being built" in capsys.readouterr().err


def test_a_record_job_records_builds_attaches_and_releases_the_waiting_cell(client, keys, sessions, run_jobs):
    [job_id] = queue_recordings(sessions, {"mw.pick-place"})
    run_id = dev_run(sessions, K3)
    assert run_jobs() == 1
    admin = auth(keys["admin"])
    job = client.get(f"{API}/jobs/{job_id}", headers=admin).json()
    assert job["state"] == "done" and job["kind"] == "record", job
    assert len(job["result"]["demonstrations"]) == 3
    packs = client.get(f"{API}/cells/{K3}/packs", headers=admin).json()
    assert len(packs) == 3 and {p["variant"] for p in packs} == {"full"}
    brief = client.get(f"{API}/cells/{K3}/brief", headers=admin).json()
    assert "3 pack(s)" in brief["text"] and "being built" not in brief["text"]
    assert client.get(f"{API}/cells/{K3}/packs.zip", headers=admin).status_code == 200
    claimed = queue.claim(sessions, "w", 30)
    assert claimed is not None and claimed.run_id == run_id
    assert queue_recordings(sessions, {"mw.pick-place"}) == []  # recorded: never again


def test_the_same_builder_and_seeds_give_the_same_pack_hashes(tmp_path):
    from worker.demos.record import record
    from worker.ingest import distill_file

    task = builtin.task_by_id("mw.door-open")
    hashes = []
    for build in ("a", "b"):
        path = tmp_path / f"{build}.hdf5"
        record(task, 1, path, backend="metaworld", image_size=64)
        _, built = distill_file(path, "metaworld", task.env_name, task.intent)
        hashes.append(sorted(pack.sha256 for _, packs in built for pack in packs))
        assert hashlib.sha256(path.read_bytes()).hexdigest()  # a file was written
    assert hashes[0] == hashes[1] and len(hashes[0]) == 3
