"""A human-judged sealed band on a rig cell, trial by trial: held until the operator confirms each scene, run
one at a time, marked by a judge key that did not develop the cell, sealed to everyone until the last
verdict; then released at once, and the leaderboard says the cell was judged by a person."""

from __future__ import annotations

import json

import pytest

from core import queue
from core.blobs import FRAME_SUFFIX, FRAMES, BlobStore
from core.database import transaction
from server.auth.service import create_key
from server.cli import main as cli
from server.client import ApiClient
from tests.conftest import auth

API = "/api/v1"
CELL = "rig.cube-handover.stock.k0"
SOURCE = "def run(api):\n    api.eef(0)\n"
NOTE_MARKER = "judge-note-marker"


@pytest.fixture
def rig_keys(sessions):
    with transaction(sessions) as session:
        keys = {role: create_key(session, kind, cells)[1] for role, kind, cells in (
            ("admin", "admin", []), ("agent", "agent", [CELL]), ("judge", "judge", [CELL]),
            ("author", "judge", [CELL]), ("freezer", "judge", [CELL]),
            ("elsewhere", "judge", ["rig.cup-inversion.stock.k0"]))}
    return keys


@pytest.fixture
def sealed(client, rig_keys):
    agent = auth(rig_keys["agent"])
    version = client.post(f"{API}/cells/{CELL}/versions", json={"source": SOURCE}, headers=agent).json()
    # Two judge keys that took part in development: one submitted a version of the cell, one froze it.
    client.post(f"{API}/cells/{CELL}/versions", json={"source": SOURCE + "# mine\n"}, headers=auth(rig_keys["author"]))
    assert client.post(f"{API}/versions/{version['id']}/freeze", headers=auth(rig_keys["freezer"])).status_code == 200
    run = client.post(f"{API}/cells/{CELL}/seal", headers=auth(rig_keys["admin"]))
    assert run.status_code == 202, run.text
    return run.json()


def band(client, key):
    response = client.get(f"{API}/cells/{CELL}/trials", headers=auth(key))
    assert response.status_code == 200, response.text
    return response.json()


def run_on_the_rig(sessions, seed: int, initial_state: dict | None = None) -> None:
    job = queue.claim(sessions, "rig-worker", 30, backends=["rig"])
    assert job is not None and job.seed == seed and job.backend == "rig"
    assert queue.record_result(sessions, job, {
        "success": None, "exit_reason": "returned", "steps": 10, "sim_time": 0.5, "wall_time": 3.0,
        "calls": {}, "error": None, "output": "", "trace": [], "timing": {},
        "environment": {"initial_state": initial_state or {"arms": {}, "frames": {}}}})


def judge(client, key, number, success=True, note=None):
    return client.post(f"{API}/cells/{CELL}/trials/{number}/judgment", json={"success": success, "note": note},
                       headers=auth(key))


def test_the_band_is_held_until_the_operator_confirms_each_trial_in_turn(client, rig_keys, sealed, sessions):
    first = band(client, rig_keys["admin"])
    assert first["size"] == 10 and first["next"] == 1 and first["under_way"] is None
    assert {t["state"] for t in first["trials"]} == {"waiting"} and {t["episode_state"] for t in first["trials"]} == {"held"}
    assert queue.claim(sessions, "rig-worker", 30, backends=["rig"]) is None  # nothing runs unconfirmed
    out_of_turn = client.post(f"{API}/cells/{CELL}/trials/2/confirm", headers=auth(rig_keys["judge"]))
    assert out_of_turn.status_code == 409 and "trial 1 comes first" in out_of_turn.json()["detail"]
    confirmed = client.post(f"{API}/cells/{CELL}/trials/1/confirm", headers=auth(rig_keys["judge"]))
    assert confirmed.status_code == 200 and confirmed.json()["under_way"] == 1 and confirmed.json()["next"] is None
    second = client.post(f"{API}/cells/{CELL}/trials/2/confirm", headers=auth(rig_keys["admin"]))
    assert second.status_code == 409 and "trial 1 is under way" in second.json()["detail"]
    assert client.post(f"{API}/cells/{CELL}/trials/1/confirm", headers=auth(rig_keys["agent"])).status_code == 404
    early = judge(client, rig_keys["judge"], 1)
    assert early.status_code == 409 and "has not run yet" in early.json()["detail"]
    run_on_the_rig(sessions, 1)
    assert queue.claim(sessions, "rig-worker", 30, backends=["rig"]) is None  # trial 2 waits for its operator


def test_only_a_judge_that_did_not_develop_the_cell_marks_a_trial(client, rig_keys, sealed, sessions):
    client.post(f"{API}/cells/{CELL}/trials/1/confirm", headers=auth(rig_keys["admin"]))
    run_on_the_rig(sessions, 1)
    for key, status, words in (("agent", 403, "only a judge key"), ("admin", 403, "only a judge key"),
                               ("author", 403, "developed or froze"), ("freezer", 403, "developed or froze"),
                               ("elsewhere", 404, "no trials")):
        response = judge(client, rig_keys[key], 1)
        assert response.status_code == status and words in response.json()["detail"], (key, response.text)
    assert judge(client, rig_keys["judge"], 1, note="x" * 2001).status_code == 422
    assert judge(client, rig_keys["judge"], 1, True, NOTE_MARKER).status_code == 200
    again = judge(client, rig_keys["judge"], 1, False)
    assert again.status_code == 409 and "judged already" in again.json()["detail"]


def test_verdicts_stay_sealed_until_the_last_trial_is_judged_then_all_are_released(client, rig_keys, sealed, sessions):
    for number in range(1, 11):
        assert client.post(f"{API}/cells/{CELL}/trials/{number}/confirm", headers=auth(rig_keys["admin"])).status_code == 200
        run_on_the_rig(sessions, number)
        if number == 10:  # every episode has run, one verdict is missing: still sealed
            run = client.get(f"{API}/runs/{sealed['id']}", headers=auth(rig_keys["admin"])).json()
            assert run["successes"] is None
            assert client.get(f"{API}/runs/{sealed['id']}/episodes/1", headers=auth(rig_keys["admin"])).status_code == 404
            assert not band(client, rig_keys["admin"])["released"]
        assert judge(client, rig_keys["judge"], number, number % 2 == 1, NOTE_MARKER).status_code == 200
        if number < 10:  # sealed to everyone, the judge included, through the band, the run and the board
            for key in ("admin", "judge"):
                body = client.get(f"{API}/cells/{CELL}/trials", headers=auth(key)).text
                assert NOTE_MARKER not in body and '"success":true' not in body.replace(" ", "")
            run = client.get(f"{API}/runs/{sealed['id']}", headers=auth(rig_keys["admin"])).json()
            assert run["successes"] is None
            assert client.get(f"{API}/runs/{sealed['id']}/episodes/1", headers=auth(rig_keys["admin"])).status_code == 404
            row = next(c for c in client.get(f"{API}/leaderboard", headers=auth(rig_keys["admin"])).json()["cells"]
                       if c["cell"] == CELL)
            assert row["sealed_state"] == "running" and row["successes"] is None
    final = band(client, rig_keys["judge"])
    assert final["released"] and final["judged"] == 10 and final["next"] is None
    assert [t["success"] for t in final["trials"]] == [n % 2 == 1 for n in range(1, 11)]
    assert final["trials"][0]["note"] == NOTE_MARKER
    episode = client.get(f"{API}/runs/{sealed['id']}/episodes/3", headers=auth(rig_keys["agent"])).json()
    assert episode["success"] is True
    row = next(c for c in client.get(f"{API}/leaderboard", headers=auth(rig_keys["admin"])).json()["cells"]
               if c["cell"] == CELL)
    assert row["sealed_state"] == "released" and row["judged_by"] == "human" and row["success_rate"] == 0.5
    assert "judged_by" in client.get(f"{API}/leaderboard.csv", headers=auth(rig_keys["admin"])).text.splitlines()[0]


def test_a_predicate_cell_has_no_trials(client, rig_keys):
    response = client.get(f"{API}/cells/mw.pick-place.stock.k0/trials", headers=auth(rig_keys["admin"]))
    assert response.status_code == 404 and "predicate" in response.json()["detail"]


def test_the_dashboard_shows_the_operator_the_next_trial_and_the_judge_a_form(client, rig_keys, sealed, sessions):
    client.cookies.set("encore_key", rig_keys["admin"])
    page = client.get(f"/cells/{CELL}/trials")
    assert page.status_code == 200 and "Scene arranged: run trial 1" in page.text
    posted = client.post(f"/cells/{CELL}/trials/1/confirm", follow_redirects=False)
    assert posted.status_code == 303
    run_on_the_rig(sessions, 1)
    client.cookies.set("encore_key", rig_keys["judge"])
    page = client.get(f"/cells/{CELL}/trials")
    assert 'action="/cells/rig.cube-handover.stock.k0/trials/1/judgment"' in page.text
    posted = client.post(f"/cells/{CELL}/trials/1/judgment", data={"success": "true", "note": "clean handover"},
                         follow_redirects=False)
    assert posted.status_code == 303
    assert band(client, rig_keys["judge"])["judged"] == 1
    client.cookies.set("encore_key", rig_keys["author"])
    assert "may not judge it" in client.get(f"/cells/{CELL}/trials").text
    client.cookies.set("encore_key", rig_keys["admin"])
    assert "human-judged" in client.get("/leaderboard").text


def test_the_operator_sees_each_trials_recorded_initial_state_and_an_agent_only_once_released(
        client, rig_keys, sealed, sessions, settings):
    """The worker stores each camera's frame before the program (worker/episode.py _initial_state): the band
    shows it, frame and arms, to the operator and the judge; the episode and its frames stay closed to the
    agent until the band is released."""
    sha = BlobStore(settings.data_dir).put(FRAMES, b"\xff\xd8 a jpeg of the arranged scene", FRAME_SUFFIX)
    arms = {"robot0": {"joints": [0.1] * 6, "eef_pos": [0.3, 0.0, 0.2], "eef_rotvec": [0, 0, 0], "jaw_width": 0.04}}
    recorded = {"arms": arms, "frames": {"cam_high": {"frame": sha, "shape": [256, 256, 3], "K": [[1, 0, 0]] * 3,
                                                      "T_base_cam": [[1, 0, 0, 0]] * 4}}}
    client.post(f"{API}/cells/{CELL}/trials/1/confirm", headers=auth(rig_keys["admin"]))
    assert band(client, rig_keys["admin"])["trials"][0]["initial_state"] is None  # not run yet
    run_on_the_rig(sessions, 1, recorded)
    frame_url = f"{API}/cells/{CELL}/trials/1/frames/{sha}"
    for key in ("admin", "judge"):
        state = band(client, rig_keys[key])["trials"][0]["initial_state"]
        assert state["arms"] == arms and state["frames"][0]["camera"] == "cam_high"
        assert state["frames"][0]["frame"] == sha and state["frames"][0]["url"] == frame_url
        got = client.get(frame_url, headers=auth(rig_keys[key]))
        assert got.status_code == 200 and got.content.startswith(b"\xff\xd8")
    other = "0" * 64
    assert client.get(f"{API}/cells/{CELL}/trials/1/frames/{other}", headers=auth(rig_keys["admin"])).status_code == 404
    for key in ("agent", "elsewhere"):  # not the cell's operators: nothing of the band, its frames or its episodes
        assert client.get(frame_url, headers=auth(rig_keys[key])).status_code == 404
        assert client.get(f"{API}/cells/{CELL}/trials", headers=auth(rig_keys[key])).status_code == 404
    agent = auth(rig_keys["agent"])
    assert client.get(f"{API}/runs/{sealed['id']}/episodes/1", headers=agent).status_code == 404
    assert client.get(f"{API}/runs/{sealed['id']}/episodes/1/frames/{sha}", headers=agent).status_code == 404
    client.cookies.set("encore_key", rig_keys["judge"])
    page = client.get(f"/cells/{CELL}/trials")
    assert "Initial states" in page.text and f"/cells/{CELL}/trials/1/frames/{sha}{FRAME_SUFFIX}" in page.text
    assert "0.3000, 0.0000, 0.2000" in page.text
    assert client.get(f"/cells/{CELL}/trials/1/frames/{sha}{FRAME_SUFFIX}").status_code == 200
    client.cookies.set("encore_key", rig_keys["agent"])
    assert client.get(f"/cells/{CELL}/trials/1/frames/{sha}{FRAME_SUFFIX}").status_code == 404
    assert client.get(f"/runs/{sealed['id']}/episodes/1/frames/{sha}{FRAME_SUFFIX}").status_code == 404
    assert client.get(f"/runs/{sealed['id']}/episodes/1").status_code == 404  # the episode page too, until released
    client.cookies.clear()
    judge(client, rig_keys["judge"], 1)
    for number in range(2, 11):  # the rest of the band, then the agent sees the recorded state too
        client.post(f"{API}/cells/{CELL}/trials/{number}/confirm", headers=auth(rig_keys["admin"]))
        run_on_the_rig(sessions, number)
        judge(client, rig_keys["judge"], number)
    episode = client.get(f"{API}/runs/{sealed['id']}/episodes/1", headers=agent).json()
    assert episode["initial_state"] == recorded and episode["environment"] is None
    assert client.get(f"{API}/runs/{sealed['id']}/episodes/1/frames/{sha}", headers=agent).status_code == 200
    client.cookies.set("encore_key", rig_keys["agent"])  # and the agent's episode page on the dashboard shows it
    page = client.get(f"/runs/{sealed['id']}/episodes/1")
    assert page.status_code == 200 and "Initial state" in page.text and "0.3000, 0.0000, 0.2000" in page.text
    frame_page_url = f"/runs/{sealed['id']}/episodes/1/frames/{sha}{FRAME_SUFFIX}"
    assert frame_page_url in page.text and client.get(frame_page_url).status_code == 200
    assert "Initial state" not in client.get(f"/runs/{sealed['id']}/episodes/2").text  # none was recorded there


def test_the_cli_lists_confirms_and_judges_trials(client, rig_keys, sealed, sessions, monkeypatch, capsys):
    """`encore trials` over this app (server/client.py's ApiClient on the test client), as the operator and the judge."""
    def client_from(args, timeout=30.0):
        client.base_url = "http://testserver/api/v1"
        client.headers["Authorization"] = f"Bearer {args.key}"
        return ApiClient("http://testserver", args.key, http=client)

    monkeypatch.setattr(cli, "client_from", client_from)

    def encore(*argv) -> tuple[int, str, str]:
        code = cli.main(list(argv))
        out, err = capsys.readouterr()
        return code, out, err

    admin, judge_key = ("--key", rig_keys["admin"]), ("--key", rig_keys["judge"])
    code, out, _ = encore("trials", CELL, *admin)
    assert code == 0 and "0 of 10 judged" in out and f"encore trials confirm {CELL} 1" in out
    code, _, err = encore("trials", "confirm", CELL, "2", *admin)
    assert code == 1 and "409" in err and "trial 1 comes first" in err
    code, _, err = encore("trials", "confirm", CELL, "one", *admin)
    assert code == 1 and "an integer" in err
    code, out, _ = encore("trials", "confirm", CELL, "1", *admin)
    assert code == 0 and "trial 1 of" in out and "queued for the rig" in out and "trial 1 is under way" in out
    run_on_the_rig(sessions, 1)
    code, _, err = encore("trials", "judge", CELL, "1", *judge_key)
    assert code == 1 and "--success or --failure" in err
    code, _, err = encore("trials", "judge", CELL, "1", "--success", *admin)
    assert code == 1 and "403" in err and "only a judge key" in err
    code, out, _ = encore("trials", "judge", CELL, "1", "--failure", "--note", NOTE_MARKER, *judge_key)
    assert code == 0 and "judged: failure" in out and "1 of 10 judged" in out and NOTE_MARKER not in out
    code, out, _ = encore("trials", CELL, "--json", *judge_key)
    listed = json.loads(out)
    assert code == 0 and listed["judged"] == 1 and listed["trials"][0]["state"] == "judged"
    assert listed["trials"][0]["success"] is None  # sealed until the band is complete
    code, _, err = encore("trials", CELL, "--success", *admin)
    assert code == 1 and "go with" in err
