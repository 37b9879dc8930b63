"""Analysis runs on a cell's packs, as jobs that a worker runs: jailed, the packs read-only as the working
directory, printed output and images back (the images through the blob store); writes, other files and
other cells refused."""

import base64

import pytest

from tests.conftest import auth

API = "/api/v1"
CELL = "mw.pick-place.stock.k3"


@pytest.fixture
def analyse(client, keys, pick_place_demos, job_done):
    response = client.post(f"{API}/tasks/mw.pick-place/demonstrations", content=pick_place_demos.read_bytes(),
                           headers={**auth(keys["admin"]), "content-type": "application/x-hdf5"})
    assert job_done(response, keys["admin"])["state"] == "done"
    agent = client.post(f"{API}/keys", json={"role": "agent", "cells": [CELL]}, headers=auth(keys["admin"])).json()["key"]

    def run(code, key=agent, cell=CELL):
        """The analysis job's result, once a worker ran it; the refusal's status if there was no job."""
        response = client.post(f"{API}/cells/{cell}/packs/analysis", json={"code": code}, headers=auth(key))
        if response.status_code != 202:
            return response.status_code
        job = job_done(response, key)
        assert job["kind"] == "analysis" and job["state"] == "done", job
        assert job["worker"] is None  # which worker ran it is for admins
        return job["result"]

    return run


def test_analysis_reads_the_packs_and_returns_output_and_images(analyse):
    result = analyse(
        "import json, os\nimport numpy as np\nimport matplotlib.pyplot as plt\n"
        "print(sorted(os.listdir('.')))\n"
        "events = json.load(open('pack_1/events.json'))['events']\n"
        "print('events', [e['kind'] for e in events])\n"
        "actions = np.load('pack_2/actions.npy')\nplt.plot(actions[:, 3])\n"
        "show(np.full((4, 4, 3), 255, np.uint8), 'white')\n")
    assert result["exit_reason"] == "returned", result
    assert "['pack_0', 'pack_1', 'pack_2']" in result["output"] and "events ['close']" in result["output"]
    assert [i["name"] for i in result["images"]] == ["white", "figure 1"]
    assert base64.b64decode(result["images"][1]["png_base64"])[:4] == b"\x89PNG"


HIDDEN = ("FileNotFoundError", "PermissionError")  # not in the child's root (mountns), or refused by Landlock
ESCAPES = [
    ("open('pack_0/pack.json', 'w').write('{}')", "jail_violation", None),
    ("open('/etc/passwd').read()", "raised", HIDDEN),
    ("import os\nos.listdir('/work')", "raised", HIDDEN),
    ("import socket\nsocket.socket()", "jail_violation", None),
    ("import os\nos.fork()", "jail_violation", None),
    ("while True:\n    pass", "wall_clock", None),
    ("1/0", "raised", ("ZeroDivisionError",)),
]


def test_analysis_is_jailed_and_scoped(analyse, keys, monkeypatch):
    import worker.analysis

    monkeypatch.setattr(worker.analysis, "WALL_SECONDS", 2.0)
    for code, exit_reason, shown in ESCAPES:
        result = analyse(code)
        assert result["exit_reason"] == exit_reason, (code, result)
        if shown:
            assert any(word in (result["error"] or "") for word in shown), code
        ok = analyse("import json\nprint(len(json.load(open('pack_0/pack.json'))['keyframes']) > 0)")
        assert ok["output"] == "True\n"  # the next run is unaffected
    assert analyse("print(1)", key=keys["other"]) == 404
    assert analyse("print(1)", cell="mw.drawer-open.stock.k3") == 404


def test_analysis_images_go_through_the_blob_store_and_its_job_is_the_callers(analyse, client, keys, settings,
                                                                             sessions):
    from core.models.jobs import Job

    result = analyse("import numpy as np\nshow(np.zeros((2, 2, 3), np.uint8), 'black')\nprint('ok')")
    assert result["output"] == "ok\n" and [i["name"] for i in result["images"]] == ["black"]
    with sessions() as session:
        job = session.query(Job).filter(Job.kind == "analysis").one()
        (stored,) = job.result["images"]
    png = base64.b64decode(result["images"][0]["png_base64"])
    assert (settings.data_dir / "analysis" / stored["sha256"][:2] / f"{stored['sha256']}.png").read_bytes() == png
    assert client.get(f"{API}/jobs/{job.id}", headers=auth(keys["other"])).status_code == 404
    assert client.get(f"{API}/jobs/{job.id}", headers=auth(keys["admin"])).json()["result"]["output"] == "ok\n"
