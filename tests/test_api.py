"""The HTTP API against the real app and a real database (SQLite, and PostgreSQL where it runs)."""

from datetime import datetime, timezone

import pytest
from sqlalchemy import func, select, update

from core.database import transaction
from core.models.auth import ApiKey
from core.models.programs import ProgramVersion
from core.models.runs import Episode, Run
from tests.conftest import PICK_PLACE_CELL, auth

API = "/api/v1"
GOOD = "def run(api):\n    api.eef()\n"


def count(sessions, model) -> int:
    with sessions() as session:
        return session.scalar(select(func.count()).select_from(model))


def submit(client, key, source=GOOD, cell=PICK_PLACE_CELL):
    return client.post(f"{API}/cells/{cell}/versions", json={"source": source}, headers=auth(key))


# --- auth and scope ---------------------------------------------------------------------------------
def test_health_needs_no_key(client):
    assert client.get(f"{API}/health").json()["status"] == "ok"


@pytest.mark.parametrize("headers,message", [({}, "missing API key"), (auth("enc_nope_nope"), "invalid"),
                                             (auth("garbage"), "invalid")])
def test_missing_or_wrong_key_is_401(client, headers, message):
    response = client.get(f"{API}/cells", headers=headers)
    assert response.status_code == 401
    assert message in response.json()["detail"]


def test_agent_sees_only_its_cells(client, keys):
    cells = client.get(f"{API}/cells", headers=auth(keys["agent"])).json()
    assert [c["id"] for c in cells] == [PICK_PLACE_CELL]
    assert len(client.get(f"{API}/cells", headers=auth(keys["admin"])).json()) > 1
    other = client.get(f"{API}/cells/mw.drawer-open.stock.k0", headers=auth(keys["agent"]))
    assert other.status_code == 404
    assert client.get(f"{API}/cells/mw.drawer-open.stock.k0/brief", headers=auth(keys["agent"])).status_code == 404


def test_a_key_sees_exactly_its_cells_until_it_is_revoked(client, keys, sessions):
    cells = [PICK_PLACE_CELL, "mw.drawer-open.stock.k0"]
    made = client.post(f"{API}/keys", json={"role": "agent", "cells": cells}, headers=auth(keys["admin"])).json()
    assert sorted(c["id"] for c in client.get(f"{API}/cells", headers=auth(made["key"])).json()) == sorted(cells)
    with transaction(sessions) as session:
        session.execute(update(ApiKey).where(ApiKey.id == made["id"]).values(revoked_at=datetime.now(timezone.utc)))
    response = client.get(f"{API}/cells", headers=auth(made["key"]))
    assert response.status_code == 401 and "revoked" in response.json()["detail"]


def test_every_response_says_the_servers_own_time(client, keys):
    for response in (client.get(f"{API}/health"), client.get(f"{API}/cells", headers=auth(keys["agent"])),
                     client.get(f"{API}/cells")):
        timing = response.headers["server-timing"]
        assert timing.startswith("app;dur=") and float(timing.removeprefix("app;dur=")) >= 0


def test_other_cells_versions_and_runs_are_404_for_an_agent(client, keys):
    version = submit(client, keys["agent"]).json()
    run = client.post(f"{API}/versions/{version['id']}/runs", json={"seeds": [51]}, headers=auth(keys["agent"])).json()
    intruder = auth(keys["other"])
    assert client.get(f"{API}/versions/{version['id']}", headers=intruder).status_code == 404
    assert client.get(f"{API}/runs/{run['id']}", headers=intruder).status_code == 404
    assert client.get(f"{API}/runs/{run['id']}/episodes/51", headers=intruder).status_code == 404
    assert client.post(f"{API}/versions/{version['id']}/runs", json={}, headers=intruder).status_code == 404
    assert client.get(f"{API}/runs", headers=intruder).json() == []
    assert submit(client, keys["other"]).status_code == 404


def test_an_episode_read_says_which_is_missing_and_hides_other_cells(client, keys):
    version = submit(client, keys["agent"]).json()
    run = client.post(f"{API}/versions/{version['id']}/runs", json={"seeds": [51]}, headers=auth(keys["agent"])).json()
    unknown = client.get(f"{API}/runs/{run['id'] + 1000}/episodes/51", headers=auth(keys["agent"]))
    other_cells = client.get(f"{API}/runs/{run['id']}/episodes/51", headers=auth(keys["other"]))
    assert unknown.status_code == other_cells.status_code == 404
    assert unknown.json()["detail"] == f"run {run['id'] + 1000} not found"
    assert other_cells.json()["detail"] == f"run {run['id']} not found"  # as if it did not exist
    no_seed = client.get(f"{API}/runs/{run['id']}/episodes/52", headers=auth(keys["agent"]))
    assert no_seed.status_code == 404 and no_seed.json()["detail"] == f"run {run['id']} has no episode for seed 52"
    episode = client.get(f"{API}/runs/{run['id']}/episodes/51", headers=auth(keys["agent"]))
    assert episode.status_code == 200 and episode.json()["seed"] == 51 and episode.json()["run"] == run["id"]


def test_keys_need_an_admin(client, keys):
    body = {"role": "agent", "cells": [PICK_PLACE_CELL]}
    assert client.post(f"{API}/keys", json=body, headers=auth(keys["agent"])).status_code == 403
    created = client.post(f"{API}/keys", json=body, headers=auth(keys["admin"]))
    assert created.status_code == 201
    new_key = created.json()["key"]
    assert client.get(f"{API}/me", headers=auth(new_key)).json() == {
        "key_id": created.json()["id"], "role": "agent", "cells": [PICK_PLACE_CELL]}
    listed = client.get(f"{API}/keys", headers=auth(keys["admin"])).json()
    assert all("key" not in k and new_key not in str(k) for k in listed)


@pytest.mark.parametrize("body,status,message", [
    ({"role": "agent", "cells": []}, 422, "at least one cell"),
    ({"role": "agent", "cells": ["nope"]}, 404, "cell 'nope' not found"),
    ({"role": "root", "cells": []}, 422, "role must be"),
])
def test_bad_key_requests(client, keys, sessions, body, status, message):
    from core.models.auth import ApiKey

    before = count(sessions, ApiKey)
    response = client.post(f"{API}/keys", json=body, headers=auth(keys["admin"]))
    assert response.status_code == status and message in response.json()["detail"]
    assert count(sessions, ApiKey) == before


# --- catalog -------------------------------------------------------------------------------------
def test_tasks_and_brief(client, keys):
    tasks = client.get(f"{API}/tasks", headers=auth(keys["agent"])).json()
    assert "mw.pick-place" in [t["id"] for t in tasks]
    brief = client.get(f"{API}/cells/{PICK_PLACE_CELL}/brief", headers=auth(keys["agent"])).json()
    assert brief["dev_seeds"] == [51, 65]
    assert brief["intent"] == "Pick up the puck and place it at the goal."
    for needle in ("api.capture(cam)", "api.move(xyz, R=None, arm=None)", "motion: 400", "51-65",
                   "wrist orientation is fixed", "are oracles", "'puck'"):
        assert needle in brief["text"]
    assert "1-50" not in brief["text"]  # the sealed band is not the agent's business


# --- program versions ------------------------------------------------------------------------------
def test_submit_json_multipart_and_raw_and_resubmit(client, keys):
    first = submit(client, keys["agent"])
    assert first.status_code == 201
    version = first.json()
    assert version["number"] == 1 and len(version["sha256"]) == 64 and version["check"]["ok"]
    again = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", headers=auth(keys["agent"]),
                        files={"file": ("p.py", GOOD.encode(), "text/x-python")})
    assert again.status_code == 200 and again.json()["id"] == version["id"]
    raw = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", headers={**auth(keys["agent"]),
                      "content-type": "text/x-python"}, content=GOOD + "# v2\n")
    assert raw.status_code == 201 and raw.json()["number"] == 2
    detail = client.get(f"{API}/versions/{version['id']}", headers=auth(keys["agent"])).json()
    assert detail["source"] == GOOD
    listed = client.get(f"{API}/cells/{PICK_PLACE_CELL}/versions", headers=auth(keys["agent"])).json()
    assert [v["number"] for v in listed] == [1, 2]


@pytest.mark.parametrize("source,status,message", [
    ("def run(api):\n    x = (\n", 422, "line 2, column 9"),
    ("def walk(api):\n    pass\n", 422, "no top-level function `run(api)`"),
    ("async def run(api):\n    pass\n", 422, "not async"),
    ("def run():\n    pass\n", 422, "must take one argument"),
    ("def run(api, extra):\n    pass\n", 422, "run(api)"),
    ("def run(api):\n    pass\n" + "# pad\n" * 20000, 422, "the limit is 65536"),
    ("def run(api):\n    pass\n" + "#" * 300_000, 413, "over the limit"),
])
def test_refused_programs_store_nothing(client, keys, sessions, source, status, message):
    response = submit(client, keys["agent"], source)
    assert response.status_code == status, response.text
    assert message in response.json()["detail"]
    assert count(sessions, ProgramVersion) == 0


def test_syntax_error_names_line_and_column(client, keys):
    body = submit(client, keys["agent"], "def run(api):\n    return 1 +\n").json()
    (violation,) = body["violations"]
    assert (violation["code"], violation["line"], violation["column"]) == ("syntax", 2, 15)


@pytest.mark.parametrize("kwargs,message", [
    ({"content": b"{not json", "headers": {"content-type": "application/json"}}, "malformed JSON"),
    ({"json": {"code": "x"}}, "string field 'source'"),
    ({"json": ["source"]}, "string field 'source'"),
    ({"content": b"\xff\xfe", "headers": {"content-type": "text/x-python"}}, "not valid UTF-8"),
    ({"content": b"x", "headers": {"content-type": "image/png"}}, "unsupported content type"),
    ({"files": {"other": ("p.py", b"def run(api): pass")}}, "'file' part"),
])
def test_malformed_submissions_are_422(client, keys, sessions, kwargs, message):
    kwargs = dict(kwargs)
    headers = {**auth(keys["agent"]), **kwargs.pop("headers", {})}
    response = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", headers=headers, **kwargs)
    assert response.status_code == 422, response.text
    assert message in response.json()["detail"]
    assert count(sessions, ProgramVersion) == 0


def test_unknown_cell_and_version(client, keys):
    assert submit(client, keys["admin"], cell="nope").json()["detail"] == "cell 'nope' not found"
    response = client.post(f"{API}/versions/999/runs", json={}, headers=auth(keys["admin"]))
    assert response.status_code == 404 and "version 999" in response.json()["detail"]
    assert client.get(f"{API}/runs/999", headers=auth(keys["admin"])).status_code == 404


# --- runs ----------------------------------------------------------------------------------------
def test_dev_run_queues_one_episode_per_seed(client, keys, sessions):
    version = submit(client, keys["agent"]).json()
    response = client.post(f"{API}/versions/{version['id']}/runs", json={"seeds": "51-53,60"},
                           headers=auth(keys["agent"]))
    assert response.status_code == 202
    run = response.json()
    assert run["seeds"] == [51, 52, 53, 60] and run["state"] == "queued" and run["total"] == 4
    assert [e["state"] for e in run["episodes"]] == ["queued"] * 4
    whole_band = client.post(f"{API}/versions/{version['id']}/runs", json={}, headers=auth(keys["agent"])).json()
    assert whole_band["seeds"] == list(range(51, 66))
    assert count(sessions, Episode) == 19


@pytest.mark.parametrize("seeds,message", [
    ("1-3", "outside the development band 51-65"),
    ([50, 51], "seeds 50 are outside"),
    ([66], "outside"),
    ("fifty", "cannot read seeds"),
    ("60-55", "bad seed range"),
    ([], "no seeds"),
])
def test_seeds_outside_the_band_are_422_and_store_nothing(client, keys, sessions, seeds, message):
    version = submit(client, keys["agent"]).json()
    response = client.post(f"{API}/versions/{version['id']}/runs", json={"seeds": seeds}, headers=auth(keys["agent"]))
    assert response.status_code == 422, response.text
    assert message in str(response.json()["detail"])
    assert count(sessions, Run) == 0 and count(sessions, Episode) == 0


def test_openapi_documents_the_api(client):
    paths = client.get("/openapi.json").json()["paths"]
    for path in ("/api/v1/cells/{cell_id}/versions", "/api/v1/versions/{version}/runs", "/api/v1/runs/{run_id}"):
        assert path in paths
    assert client.get("/docs").status_code == 200
