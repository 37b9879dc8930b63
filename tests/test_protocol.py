"""The paper's protocol on every route (issue 13): an agent key never sees the success predicate of a
development episode (unless an admin turned development feedback on), development is bounded per cell
and shared fairly between cells, an agent sees only its own cells' tasks and no server internals, it can
fetch the frames its program captured, and a version is named unambiguously by CELL@NUMBER."""

from __future__ import annotations

import json
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import timedelta

import pytest
from sqlalchemy import func, select

from server.agents import service as agents
from server.agents.tools import CellTools
from core.blobs import FRAME_SUFFIX, FRAMES, BlobStore
from server.catalog import development
from server.client import ApiClient
from core.database import transaction, utcnow
from core.models.catalog import Cell
from core.models.programs import ProgramVersion
from core import queue
from core.models.runs import Episode, Run
from tests.conftest import PICK_PLACE_CELL, auth

API = "/api/v1"
GOOD = "def run(api):\n    api.capture('corner')\n"
SECRET = "/work/secret/server/path.py"  # stands for anything internal: paths, hosts, tracebacks
FRAME = b"\xff\xd8\xff\xe0 a captured frame"


def submit(client, key, source=GOOD, cell=PICK_PLACE_CELL):
    response = client.post(f"{API}/cells/{cell}/versions", json={"source": source}, headers=auth(key))
    assert response.status_code in (200, 201), response.text
    return response.json()


def dev_run(client, key, version, seeds="51-52"):
    return client.post(f"{API}/versions/{version}/runs", json={"seeds": seeds}, headers=auth(key))


def finish_all(sessions, frame_sha: str, success: bool = True) -> None:
    """Record a result for every queued episode as a worker would (a legacy "success" ending included)."""
    while (job := queue.claim(sessions, "host-7:1234:abc", 30)) is not None:
        ended = "success" if success else "returned"
        assert queue.record_result(sessions, job, {
            "success": success, "exit_reason": ended, "steps": 42, "sim_time": 0.5, "wall_time": 1.0,
            "calls": {"by_call": {"capture": 1}, "by_family": {"capture": 1}, "limits": {"capture": 60}},
            "error": None, "output": "printed", "environment": {"versions": {"mujoco": "3.3.0"}, "jail": ["seccomp"]},
            "trace": [{"i": 0, "call": "capture", "args": {"cam": "corner"}, "result": {}, "frame": frame_sha,
                       "t_sim": 0.0, "step": 0},
                      {"i": 1, "call": "move", "args": {}, "ended": ended, "t_sim": 0.5, "step": 42}],
            "timing": {"program": 0.1}, "video": "ab" * 32})


@pytest.fixture
def frame_sha(settings) -> str:
    return BlobStore(settings.data_dir).put(FRAMES, FRAME, FRAME_SUFFIX)


@pytest.fixture
def finished(client, keys, sessions, frame_sha):
    """A finished development run of the agent's cell in which every episode succeeded."""
    version = submit(client, keys["agent"])
    run = dev_run(client, keys["agent"], version["ref"]).json()
    finish_all(sessions, frame_sha)
    return run["id"]


def leaks_success(text: str) -> bool:
    compact = text.replace(" ", "")
    return any(needle in compact for needle in ('"success":true', '"success":false', '"exit_reason":"success"',
                                                '"ended":"success"', "successes\":2"))


# --- the success signal ---------------------------------------------------------------------------
def test_an_agent_key_never_sees_development_success_and_an_admin_does(client, keys, finished):
    agent, admin = auth(keys["agent"]), auth(keys["admin"])
    for path in (f"/runs/{finished}", f"/runs?cell={PICK_PLACE_CELL}", f"/runs/{finished}/episodes/51",
                 "/leaderboard", "/leaderboard.csv"):
        response = client.get(f"{API}{path}", headers=agent)
        assert response.status_code == 200 and not leaks_success(response.text), (path, response.text[:400])
    run = client.get(f"{API}/runs/{finished}", headers=agent).json()
    assert run["successes"] is None and {e["exit_reason"] for e in run["episodes"]} == {"ended"}
    episode = client.get(f"{API}/runs/{finished}/episodes/51", headers=agent).json()
    assert episode["success"] is None and episode["trace"][1]["ended"] == "ended" and episode["steps"] == 42
    assert episode["video"] is None and episode["environment"] is None  # scene camera and internals: admins'
    board = client.get(f"{API}/leaderboard", headers=agent).json()
    (row,) = board["cells"]
    assert row["dev_success_by_version"] == {} and row["first_dev_success_version"] is None
    assert board["development"][0]["cells_with_a_dev_success"] is None
    # the admin sees what the benchmark judged
    shown = client.get(f"{API}/runs/{finished}", headers=admin).json()
    assert shown["successes"] == 2 and shown["episodes"][0]["success"] is True
    assert shown["episodes"][0]["exit_reason"] == "success"
    detail = client.get(f"{API}/runs/{finished}/episodes/51", headers=admin).json()
    assert detail["video"] == "ab" * 32 and detail["environment"]["jail"] == ["seccomp"]
    (admin_row,) = [c for c in client.get(f"{API}/leaderboard", headers=admin).json()["cells"]
                    if c["cell"] == PICK_PLACE_CELL]
    assert admin_row["first_dev_success_version"] == 1


def test_nor_in_the_event_stream_or_the_dashboard(client, keys, finished):
    for key in (keys["agent"],):
        events = client.get(f"/events/runs/{finished}", headers={"Cookie": f"encore_key={key}"})
        assert events.status_code == 200 and '"successes":null' in events.text and not leaks_success(events.text)
        for page in (f"/runs/{finished}", f"/runs/{finished}/episodes/51", f"/cells/{PICK_PLACE_CELL}", "/leaderboard",
                     "/", "/runs"):
            html = client.get(page, headers={"Cookie": f"encore_key={key}"}).text
            assert '<span class="badge good">success</span>' not in html, page
            assert '<span class="badge bad">failure</span>' not in html, page
            assert "successes</span>" not in html and "dev successes" not in html, page
    admin = client.get(f"/runs/{finished}", headers={"Cookie": f"encore_key={keys['admin']}"}).text
    assert '<span class="badge good">success</span>' in admin


def test_nor_in_the_development_tools(client, keys, sessions, frame_sha, monkeypatch):
    """The tools the built-in loop and MCP serve, over this app, with the agent's key."""
    monkeypatch.setattr("server.agents.tools.POLL_SECONDS", 0.05)
    client.base_url = "http://testserver/api/v1"
    client.headers.update(auth(keys["agent"]))
    tools = CellTools("http://testserver", keys["agent"], PICK_PLACE_CELL, api=ApiClient("http://testserver", keys["agent"], http=client))
    submitted = json.loads(tools.call("submit_program", {"source": GOOD})[0]["text"])
    assert submitted["version"] == f"{PICK_PLACE_CELL}@1"
    worker = threading.Thread(target=lambda: (time.sleep(0.3), finish_all(sessions, frame_sha)))
    worker.start()
    told = tools.call("run_development", {"version": submitted["version"], "seeds": "51"})[0]["text"]
    worker.join()
    assert "success" not in told and '"ended": "the episode ended"' in told and frame_sha in told
    run = json.loads(told)
    (image,) = tools.call("read_frame", {"run": run["run"], "seed": 51, "frame": frame_sha})
    assert image["type"] == "image" and image["media_type"] == "image/jpeg"


def test_development_feedback_is_an_admins_choice_and_the_brief_says_so(client, keys, finished):
    agent, admin = auth(keys["agent"]), auth(keys["admin"])
    brief = client.get(f"{API}/cells/{PICK_PLACE_CELL}/brief", headers=agent).json()["text"]
    assert "You are not told whether a development episode succeeded" in brief
    assert "never because the task was achieved" in brief and "success predicate holds" not in brief
    refused = client.patch(f"{API}/cells/{PICK_PLACE_CELL}/development", json={"feedback": True}, headers=agent)
    assert refused.status_code == 403
    cell = client.patch(f"{API}/cells/{PICK_PLACE_CELL}/development", json={"feedback": True}, headers=admin).json()
    assert cell["development"]["feedback"] is True
    assert client.get(f"{API}/runs/{finished}", headers=agent).json()["successes"] == 2
    assert client.get(f"{API}/runs/{finished}/episodes/51", headers=agent).json()["success"] is True
    assert "Development feedback is on" in client.get(f"{API}/cells/{PICK_PLACE_CELL}/brief", headers=agent).json()["text"]


# --- bounded development --------------------------------------------------------------------------
def test_the_cell_shows_what_is_left_and_the_brief_states_the_budget(client, keys):
    agent = auth(keys["agent"])
    version = submit(client, keys["agent"])
    assert dev_run(client, keys["agent"], version["ref"], "51-53").status_code == 202
    d = client.get(f"{API}/cells/{PICK_PLACE_CELL}", headers=agent).json()["development"]
    assert d["episodes"] == {"budget": 100, "used": 3, "left": 97}
    assert d["versions"] == {"budget": 20, "used": 1, "left": 19}
    assert d["queued"] == 3 and d["queue_cap"] == development.QUEUE_CAP and d["feedback"] is False
    brief = client.get(f"{API}/cells/{PICK_PLACE_CELL}/brief", headers=agent).json()
    assert "100 development episodes in all" in brief["text"] and "At most 20 program versions" in brief["text"]
    assert brief["development"]["episodes"]["left"] == 97
    assert "97 of 100 episodes" in client.get(f"/cells/{PICK_PLACE_CELL}",
                                              headers={"Cookie": f"encore_key={keys['agent']}"}).text


def concurrently(calls, workers: int = 8) -> list:
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(lambda call: call(), calls))


def test_concurrent_runs_cannot_overshoot_the_episode_budget(client, keys, sessions):
    client.patch(f"{API}/cells/{PICK_PLACE_CELL}/development", json={"episodes": 5}, headers=auth(keys["admin"]))
    version = submit(client, keys["agent"])
    responses = concurrently([lambda s=s: dev_run(client, keys["agent"], version["id"], str(51 + s % 15))
                              for s in range(12)])
    codes = sorted(r.status_code for r in responses)
    assert codes == [202] * 5 + [429] * 7, [r.text for r in responses]
    spent = next(r for r in responses if r.status_code == 429).json()
    assert "development episode budget" in spent["detail"] and spent["budget"] == "episodes"
    with sessions() as session:
        assert session.scalar(select(func.count(Episode.id))) == 5


def test_concurrent_submissions_cannot_overshoot_the_version_budget(client, keys, sessions):
    client.patch(f"{API}/cells/{PICK_PLACE_CELL}/development", json={"versions": 3}, headers=auth(keys["admin"]))
    responses = concurrently([lambda i=i: client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", headers=auth(keys["agent"]),
                                                      json={"source": f"{GOOD}# {i}\n"}) for i in range(8)])
    assert sorted(r.status_code for r in responses) == [201] * 3 + [429] * 5, [r.text for r in responses]
    assert "program version budget" in next(r for r in responses if r.status_code == 429).json()["detail"]
    with sessions() as session:
        assert session.scalar(select(func.count(ProgramVersion.id))) == 3
    again = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", headers=auth(keys["agent"]),
                        json={"source": f"{GOOD}# 0\n"})
    assert again.status_code in (200, 429)  # identical source is no new version


def test_no_verification_loop_and_the_queue_cap(client, keys, sessions):
    admin = auth(keys["admin"])
    version = submit(client, keys["agent"])
    assert dev_run(client, keys["agent"], version["ref"], "51-65").status_code == 202
    assert dev_run(client, keys["agent"], version["ref"], "51-65").status_code == 202
    full = dev_run(client, keys["agent"], version["ref"], "51")
    assert full.status_code == 429 and "at most 30 may wait" in full.json()["detail"]
    client.patch(f"{API}/cells/{PICK_PLACE_CELL}/development", json={"episodes": 0}, headers=admin)
    none = dev_run(client, keys["agent"], version["ref"], "51")
    assert none.status_code == 429 and "budget" in none.json()["detail"]
    assert "verification loop is removed" in client.get(f"{API}/cells/{PICK_PLACE_CELL}/brief",
                                                         headers=auth(keys["agent"])).json()["text"]
    noverify = client.get(f"{API}/cells/mw.pick-place.stock.k3-noverify", headers=admin).json()
    assert noverify["development"]["episodes"]["budget"] == 0  # the catalog's ablation arm


def test_the_queue_serves_cells_round_robin_and_a_sealed_band_first_within_its_head_start(client, keys, sessions):
    admin = auth(keys["admin"])
    cells = [PICK_PLACE_CELL, "mw.drawer-open.stock.k0", "mw.door-open.stock.k0"]
    for cell in cells[:2]:  # two agents queue runs, the first a long one before the second
        version = submit(client, keys["admin"], cell=cell)
        for seeds in ("51-65", "51-55"):
            assert dev_run(client, keys["admin"], version["ref"], seeds).status_code == 202
    sealed = submit(client, keys["admin"], cell=cells[2])
    assert client.post(f"{API}/versions/{sealed['ref']}/freeze", headers=admin).status_code == 200
    assert client.post(f"{API}/cells/{cells[2]}/seal", headers=admin).status_code == 202
    served = []
    for _ in range(9):
        job = queue.claim(sessions, "w", 30)
        with sessions() as session:
            served.append(session.get(Run, job.run_id).cell_id)
    # each cell once in turn; then the sealed band, whose cell counts as served a minute earlier
    assert served == cells + [cells[2]] * 6, served
    with transaction(sessions) as session:  # the development cells have now waited longer than the head start
        for cell in cells[:2]:
            session.get(Cell, cell).last_served_at = utcnow() - queue.SEALED_HEAD_START - timedelta(seconds=5)
    then = []
    for _ in range(3):
        job = queue.claim(sessions, "w", 30)
        with sessions() as session:
            then.append(session.get(Run, job.run_id).cell_id)
    assert then == cells, then  # round-robin again: a sealed band cannot keep development waiting for long


def test_the_budget_rule_holds_for_the_built_in_loop_too(client, keys, sessions):
    """The loop's tools use a session's own agent key: the same routes, the same budget."""
    with transaction(sessions) as session:
        development.configure(session, PICK_PLACE_CELL, episodes=1)
        agent = agents.create(session, _admin(session, keys["admin"]), PICK_PLACE_CELL, "m", {})
        agent_id = agent.id
    claimed = agents.claim(sessions, "runner", 60)
    assert claimed[0] == agent_id
    client.base_url = "http://testserver/api/v1"
    client.headers.update(auth(claimed[1]))
    tools = CellTools("http://testserver", claimed[1], PICK_PLACE_CELL, api=ApiClient("http://testserver", claimed[1], http=client))
    version = json.loads(tools.call("submit_program", {"source": GOOD})[0]["text"])["version"]
    with pytest.raises(Exception, match="development episode budget"):
        tools.call("run_development", {"version": version, "seeds": "51-52"})


def _admin(session, key: str):
    from server.auth.service import authenticate

    return authenticate(session, key)


# --- scope and hygiene ------------------------------------------------------------------------------
def test_an_agent_sees_only_its_own_tasks_without_benchmark_names(client, keys):
    agent, admin = auth(keys["agent"]), auth(keys["admin"])
    tasks = client.get(f"{API}/tasks", headers=agent).json()
    assert [t["id"] for t in tasks] == ["mw.pick-place"]
    assert tasks[0]["env_name"] is None and tasks[0]["backend"] is None and "pick-place-v3" not in json.dumps(tasks)
    assert client.get(f"{API}/tasks/mw.drawer-open", headers=agent).status_code == 404
    assert client.get(f"{API}/tasks/mw.pick-place", headers=agent).json()["env_name"] is None
    assert client.get(f"{API}/tasks/mw.pick-place", headers=admin).json()["env_name"] == "pick-place-v3"
    assert len(client.get(f"{API}/tasks", headers=admin).json()) > 1
    page = client.get("/tasks/mw.pick-place", headers={"Cookie": f"encore_key={keys['agent']}"}).text
    assert "pick-place-v3" not in page
    assert client.get("/tasks/mw.drawer-open", headers={"Cookie": f"encore_key={keys['agent']}"}).status_code == 404


def test_infrastructure_failures_and_failed_sessions_tell_an_agent_no_internals(client, keys, sessions):
    version = submit(client, keys["agent"])
    run = dev_run(client, keys["agent"], version["ref"], "51").json()
    for _ in range(3):
        assert queue.record_infra_failure(sessions, queue.claim(sessions, "host-7:1234:abc", 30),
                                          f"Traceback (most recent call last):\n  File \"{SECRET}\"", 3)
    for key, hidden in ((keys["agent"], True), (keys["admin"], False)):
        body = client.get(f"{API}/runs/{run['id']}/episodes/51", headers=auth(key)).text
        assert (SECRET not in body and "host-7" not in body) is hidden, body
        html = client.get(f"/runs/{run['id']}/episodes/51", headers={"Cookie": f"encore_key={key}"}).text
        assert (SECRET not in html and "host-7" not in html) is hidden
    with transaction(sessions) as session:
        agent = agents.create(session, _admin(session, keys["admin"]), PICK_PLACE_CELL, "m", {})
        agent_id = agent.id
    agents.fail(sessions, agent_id, f"Traceback (most recent call last):\n  File \"{SECRET}\", line 1")
    seen = client.get(f"{API}/agent-sessions/{agent_id}", headers=auth(keys["agent"])).json()
    assert seen["error"] == agents.AGENT_ERROR and SECRET not in json.dumps(seen)
    assert SECRET in client.get(f"{API}/agent-sessions/{agent_id}", headers=auth(keys["admin"])).json()["error"]
    assert "version" not in client.get(f"{API}/health").json()


def test_an_agent_fetches_the_frames_its_program_captured(client, keys, finished, frame_sha):
    url = f"{API}/runs/{finished}/episodes/51/frames/{frame_sha}"
    frame = client.get(url, headers=auth(keys["agent"]))
    assert frame.status_code == 200 and frame.content == FRAME and frame.headers["content-type"] == "image/jpeg"
    assert client.get(url, headers=auth(keys["other"])).status_code == 404
    assert client.get(f"{API}/runs/{finished}/episodes/51/frames/{'1' * 64}", headers=auth(keys["agent"])).status_code == 404
    assert client.get(f"{API}/runs/{finished}/episodes/51/frames/..%2f..%2fx", headers=auth(keys["agent"])).status_code in (404, 422)


# --- version names ------------------------------------------------------------------------------------
def test_a_version_is_named_cell_at_number_everywhere(client, keys):
    submit(client, keys["admin"], cell="mw.drawer-open.stock.k0")  # other versions exist already
    submit(client, keys["admin"], cell="mw.drawer-open.stock.k0", source=GOOD + "# 2\n")
    version = submit(client, keys["agent"])
    assert version["ref"] == f"{PICK_PLACE_CELL}@1" and version["number"] == 1 and version["id"] == 3
    run = dev_run(client, keys["agent"], f"{PICK_PLACE_CELL}@1", "51")
    assert run.status_code == 202 and run.json()["version"] == version["id"]
    assert run.json()["version_ref"] == f"{PICK_PLACE_CELL}@1"
    assert client.get(f"{API}/versions/{PICK_PLACE_CELL}@1", headers=auth(keys["agent"])).json()["id"] == 3
    assert client.get(f"{API}/versions/3", headers=auth(keys["agent"])).json()["ref"] == f"{PICK_PLACE_CELL}@1"
    missing = client.get(f"{API}/versions/{PICK_PLACE_CELL}@2", headers=auth(keys["agent"]))
    assert missing.status_code == 404 and "has no version 2" in missing.json()["detail"]
    assert client.get(f"{API}/versions/mw.drawer-open.stock.k0@1", headers=auth(keys["agent"])).status_code == 404
    assert client.get(f"{API}/versions/1", headers=auth(keys["agent"])).status_code == 404
    assert client.get(f"{API}/versions/99999999999", headers=auth(keys["agent"])).status_code == 422
    frozen = client.post(f"{API}/versions/{PICK_PLACE_CELL}@1/freeze", headers=auth(keys["agent"]))
    assert frozen.status_code == 200 and frozen.json()["ref"] == f"{PICK_PLACE_CELL}@1"


# --- the HTTP contract ---------------------------------------------------------------------------------
def test_the_openapi_document_declares_bearer_keys_errors_and_bounds(client):
    document = client.get("/openapi.json").json()
    assert document["components"]["securitySchemes"]["HTTPBearer"] == {
        "type": "http", "scheme": "bearer", "description": "an Encore API key (admin or agent)"}
    for path, operations in document["paths"].items():
        for method, operation in operations.items():
            if path == "/api/v1/health":
                continue
            assert operation["security"] == [{"HTTPBearer": []}], (path, method)
            responses = operation["responses"]
            assert "401" in responses, (path, method)
            for code, response in responses.items():
                if code.startswith("4"):
                    schema = response["content"]["application/json"]["schema"]
                    assert schema == {"$ref": "#/components/schemas/ErrorOut"}, (path, method, code)
            for parameter in operation.get("parameters", []):
                if parameter["schema"].get("type") == "integer":
                    assert "maximum" in parameter["schema"], (path, method, parameter["name"])
    runs = document["paths"]["/api/v1/versions/{version}/runs"]["post"]["responses"]
    assert {"404", "409", "422", "429"} <= set(runs)
