"""Demonstrations over HTTP: upload (checked at once for size and signature, then a job that a worker
distils, all or nothing, exactly once), packs attached to the cells whose arm calls for them, and served
to those cells' agents only."""

import io
import json
import zipfile

import pytest
from sqlalchemy import func, select

from core.models.packs import Demonstration, Pack
from tests.conftest import PICK_PLACE_CELL, auth

API = "/api/v1"
HDF5 = {"content-type": "application/x-hdf5"}


def upload(client, key, data, task="mw.pick-place"):
    return client.post(f"{API}/tasks/{task}/demonstrations", content=data, headers={**auth(key), **HDF5})


def stored(sessions, settings) -> tuple[int, int, list]:
    with sessions() as session:
        demos = session.scalar(select(func.count()).select_from(Demonstration))
        packs = session.scalar(select(func.count()).select_from(Pack))
    files = sorted(p.name for p in settings.data_dir.rglob("*") if p.is_file())
    return demos, packs, files


@pytest.fixture
def uploaded(client, keys, pick_place_demos, job_done):
    response = upload(client, keys["admin"], pick_place_demos.read_bytes())
    assert response.json()["kind"] == "ingest" and response.json()["state"] == "queued"
    job = job_done(response, keys["admin"])
    assert job["state"] == "done", job
    return job["result"]


def test_an_upload_becomes_packs_for_every_arm(client, keys, uploaded, sessions):
    assert len(uploaded["demonstrations"]) == 3
    assert all(set(d["packs"]) == {"full", "images", "raw"} for d in uploaded["demonstrations"])
    admin = auth(keys["admin"])
    counts = {arm: client.get(f"{API}/cells/mw.pick-place.stock.{arm}/packs", headers=admin).json()
              for arm in ("k0", "k1", "k3", "k3-images", "k3-raw")}
    assert [len(counts[a]) for a in ("k0", "k1", "k3", "k3-images", "k3-raw")] == [0, 1, 3, 3, 3]
    assert {p["variant"] for p in counts["k3-images"]} == {"images"}
    assert counts["k1"][0]["sha256"] == uploaded["demonstrations"][0]["packs"]["full"]
    assert len(client.get(f"{API}/cells/mw.pick-place.pos.k3/packs", headers=admin).json()) == 3
    assert "mw.pick-place.pos.k1" in uploaded["cells"]


def test_uploading_the_same_file_again_adds_nothing(client, keys, uploaded, pick_place_demos, sessions, settings,
                                                    job_done):
    before = stored(sessions, settings)
    again = job_done(upload(client, keys["admin"], pick_place_demos.read_bytes()), keys["admin"])
    assert again["state"] == "done" and again["result"]["file_sha256"] == uploaded["file_sha256"]
    assert stored(sessions, settings) == before


def test_the_brief_lists_the_packs_and_the_agent_downloads_them(client, keys, uploaded, settings):
    agent_key = client.post(f"{API}/keys", json={"role": "agent", "cells": ["mw.pick-place.stock.k3"]},
                            headers=auth(keys["admin"])).json()["key"]
    agent = auth(agent_key)
    brief = client.get(f"{API}/cells/mw.pick-place.stock.k3/brief", headers=agent).json()
    assert len(brief["packs"]) == 3 and "events.json" in brief["text"] and brief["packs"][0] in brief["text"]
    archive = client.get(f"{API}/cells/mw.pick-place.stock.k3/packs.zip", headers=agent)
    assert archive.status_code == 200 and archive.headers["content-type"] == "application/zip"
    with zipfile.ZipFile(io.BytesIO(archive.content)) as z:
        manifest = json.loads(z.read("manifest.json"))
        assert [p["sha256"] for p in manifest["packs"]] == brief["packs"]
        names = z.namelist()
    assert "pack_0/pack.json" in names and any(n.startswith("pack_2/keyframes/") and n.endswith(".png") for n in names)
    sha = brief["packs"][0]
    keyframe = json.loads(client.get(f"{API}/cells/mw.pick-place.stock.k3/packs/{sha}/files/pack.json",
                                     headers=agent).content)["keyframes"][0]["views"]["corner"]
    image = client.get(f"{API}/cells/mw.pick-place.stock.k3/packs/{sha}/files/{keyframe}", headers=agent)
    assert image.headers["content-type"] == "image/png" and image.content[:4] == b"\x89PNG"
    single = client.get(f"{API}/cells/mw.pick-place.stock.k3/packs/{sha}", headers=agent)
    assert single.status_code == 200 and __import__("hashlib").sha256(single.content).hexdigest() == sha


def test_other_cells_packs_are_404(client, keys, uploaded):
    sha = uploaded["demonstrations"][0]["packs"]["full"]
    other = auth(keys["other"])  # an agent of mw.drawer-open.stock.k0
    for path in (f"/cells/{PICK_PLACE_CELL.replace('k0', 'k3')}/packs", f"/cells/mw.pick-place.stock.k3/packs.zip",
                 f"/cells/mw.pick-place.stock.k3/packs/{sha}", f"/cells/mw.pick-place.stock.k3/packs/{sha}/files/pack.json"):
        assert client.get(f"{API}{path}", headers=other).status_code == 404
    # a pack that exists, asked for through a cell that does not have it
    mine = auth(keys["agent"])  # an agent of mw.pick-place.stock.k0, which has no packs
    assert client.get(f"{API}/cells/{PICK_PLACE_CELL}/packs/{sha}", headers=mine).status_code == 404
    assert client.get(f"{API}/cells/{PICK_PLACE_CELL}/packs", headers=mine).json() == []


@pytest.mark.parametrize("make,message", [
    (lambda data: b"GIF89a" + data[6:], "not an HDF5 file"),
    (lambda data: b"", "not an HDF5 file"),
])
def test_obviously_bad_uploads_are_refused_at_once_and_store_nothing(client, keys, pick_place_demos, sessions,
                                                                      settings, run_jobs, make, message):
    response = upload(client, keys["admin"], make(pick_place_demos.read_bytes()))
    assert response.status_code == 422 and message in response.json()["detail"]
    assert run_jobs() == 0  # no job was queued
    assert stored(sessions, settings)[:2] == (0, 0) and stored(sessions, settings)[2] == []


@pytest.mark.parametrize("task,make,message", [
    ("mw.pick-place", lambda data: data[:60_000], "not a usable demonstration file"),
    ("mw.drawer-open", lambda data: data, "records environment 'pick-place-v3'"),
])
def test_a_bad_file_fails_its_job_with_the_reason_and_stores_nothing(client, keys, pick_place_demos, sessions,
                                                                      settings, job_done, task, make, message):
    job = job_done(upload(client, keys["admin"], make(pick_place_demos.read_bytes()), task=task), keys["admin"])
    assert job["state"] == "failed" and message in job["error"] and job["result"] is None, job
    assert job["attempt"] == 1  # the file's fault: not retried
    assert stored(sessions, settings)[:2] == (0, 0) and stored(sessions, settings)[2] == []


def test_two_workers_racing_on_one_upload_make_its_packs_once(client, keys, pick_place_demos, sessions, settings):
    """A worker whose lease expired mid-job (the job taken over and finished by another) records nothing."""
    from core import jobs
    from worker import ingest
    from core.blobs import BlobStore

    response = upload(client, keys["admin"], pick_place_demos.read_bytes())
    assert response.status_code == 202
    blobs = BlobStore(settings.data_dir)
    first = jobs.claim_job(sessions, "worker-a", lease_seconds=-1)  # leased, already expired
    assert jobs.claim_job(sessions, "worker-b", lease_seconds=30) is None  # held: nobody else claims it
    assert jobs.reap(sessions, max_attempts=3) == 1
    second = jobs.claim_job(sessions, "worker-b", lease_seconds=30)
    assert second.id == first.id and second.attempt == first.attempt + 1
    assert ingest.run(sessions, blobs, second) is True
    assert ingest.run(sessions, blobs, first) is False  # fenced out: its rows roll back
    assert jobs.fail(sessions, first, "late") is False
    demos, packs, _ = stored(sessions, settings)
    assert (demos, packs) == (3, 9)
    job = client.get(f"{API}/jobs/{first.id}", headers=auth(keys["admin"])).json()
    assert job["state"] == "done" and job["attempt"] == 2 and len(job["result"]["demonstrations"]) == 3


def test_two_worker_loops_claiming_one_upload_at_once_run_it_once(client, keys, pick_place_demos, sessions, settings):
    import threading

    from worker.main import WorkerLoop

    job = upload(client, keys["admin"], pick_place_demos.read_bytes()).json()
    loops = [WorkerLoop(settings, f"worker-{i}") for i in range(2)]
    start, ran = threading.Barrier(2), []

    def work(loop):
        start.wait()
        ran.append(loop.step_job())

    threads = [threading.Thread(target=work, args=(loop,)) for loop in loops]
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(120)
    finally:
        for loop in loops:
            loop.close()
    assert sorted(ran) == [False, True]
    assert stored(sessions, settings)[:2] == (3, 9)
    assert client.get(f"{API}/jobs/{job['id']}", headers=auth(keys["admin"])).json()["attempt"] == 1


def test_a_worker_without_the_tasks_backend_does_not_claim_its_ingest(client, keys, pick_place_demos, sessions):
    from core import jobs

    assert upload(client, keys["admin"], pick_place_demos.read_bytes()).status_code == 202
    assert jobs.claim_job(sessions, "libero-worker", 30, backends={"libero"}) is None
    claimed = jobs.claim_job(sessions, "metaworld-worker", 30, backends={"metaworld"})
    assert claimed is not None and claimed.kind == "ingest" and claimed.requires == "metaworld"


def test_an_agent_cannot_read_another_keys_job(client, keys, pick_place_demos):
    job = upload(client, keys["admin"], pick_place_demos.read_bytes()).json()
    assert client.get(f"{API}/jobs/{job['id']}", headers=auth(keys["agent"])).status_code == 404
    assert client.get(f"{API}/jobs/{job['id'] + 1000}", headers=auth(keys["admin"])).status_code == 404
    assert client.get(f"{API}/jobs/{job['id']}", headers=auth(keys["admin"])).json()["state"] == "queued"


def test_an_oversize_upload_is_413(client, keys, pick_place_demos, sessions, settings):
    client.app.state.settings = settings.model_copy(update={"max_upload_bytes": 1000})
    response = upload(client, keys["admin"], pick_place_demos.read_bytes())
    assert response.status_code == 413 and "upload" in response.json()["detail"]
    assert stored(sessions, settings)[:2] == (0, 0) and stored(sessions, settings)[2] == []


def test_uploads_need_an_admin_and_a_known_task(client, keys, pick_place_demos):
    assert upload(client, keys["agent"], pick_place_demos.read_bytes()).status_code == 403
    assert upload(client, keys["admin"], pick_place_demos.read_bytes(), task="mw.nope").status_code == 404
