"""Demonstrations over HTTP: upload (validated, size-limited, all or nothing), packs attached to the
cells whose arm calls for them, and served to those cells' agents only."""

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
def uploaded(client, keys, pick_place_demos):
    response = upload(client, keys["admin"], pick_place_demos.read_bytes())
    assert response.status_code == 201, response.text
    return response.json()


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


def test_uploading_the_same_file_again_adds_nothing(client, keys, uploaded, pick_place_demos, sessions, settings):
    before = stored(sessions, settings)
    again = upload(client, keys["admin"], pick_place_demos.read_bytes())
    assert again.status_code == 201 and again.json()["file_sha256"] == uploaded["file_sha256"]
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


@pytest.mark.parametrize("make,status,message", [
    (lambda data: data[:60_000], 422, "not a usable demonstration file"),
    (lambda data: b"GIF89a" + data[6:], 422, "not an HDF5 file"),
    (lambda data: b"", 422, "not an HDF5 file"),
])
def test_bad_uploads_are_refused_and_store_nothing(client, keys, pick_place_demos, sessions, settings,
                                                   make, status, message):
    response = upload(client, keys["admin"], make(pick_place_demos.read_bytes()))
    assert response.status_code == status and message in response.json()["detail"]
    assert stored(sessions, settings)[:2] == (0, 0) and stored(sessions, settings)[2] == []


def test_a_file_of_another_task_is_refused(client, keys, pick_place_demos, sessions, settings):
    response = upload(client, keys["admin"], pick_place_demos.read_bytes(), task="mw.drawer-open")
    assert response.status_code == 422 and "records environment 'pick-place-v3'" in response.json()["detail"]
    assert stored(sessions, settings)[:2] == (0, 0)


def test_an_oversize_upload_is_413(client, keys, pick_place_demos, sessions, settings):
    client.app.state.settings = settings.model_copy(update={"max_upload_bytes": 1000})
    response = upload(client, keys["admin"], pick_place_demos.read_bytes())
    assert response.status_code == 413 and "upload" in response.json()["detail"]
    assert stored(sessions, settings)[:2] == (0, 0) and stored(sessions, settings)[2] == []


def test_uploads_need_an_admin_and_a_known_task(client, keys, pick_place_demos):
    assert upload(client, keys["agent"], pick_place_demos.read_bytes()).status_code == 403
    assert upload(client, keys["admin"], pick_place_demos.read_bytes(), task="mw.nope").status_code == 404
