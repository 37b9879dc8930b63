"""The dashboard's pages, media and live events: every page for admin, agent, another agent and no key;
scope (an agent sees only its cells, everything else is a 404 page, admin pages a 403); a sealed run
mid-band shows only how many episodes finished, on every page and in every event; sign-in cookies;
forms; and the worker's episode video and captured frames."""

import json
import re
import threading
import time
from datetime import datetime, timezone

import numpy as np
import pytest
from sqlalchemy import select

from core.models.agents import AgentSession
from core.models.jobs import Job
from core.models.auth import ApiKey
from core.blobs import BlobStore
from core.database import transaction
from core import queue
from tests.conftest import PICK_PLACE_CELL, auth
from tests.test_sealing import fill, get_routes
from worker import video

API = "/api/v1"
MARKER = "sealed-outcome-marker"
DEV_OUTPUT = 'development-output-line <script>alert("x")</script>'
SOURCE = "def run(api):\n    api.eef()\n"
SOURCE_V2 = "def run(api):\n    frame = api.capture('corner')\n    api.log('seen', frame['time'])\n"
PACK_CELL = "mw.pick-place.stock.k3"
PAGE_PREFIXES = ("/api/", "/docs", "/redoc", "/openapi")


def cookie(key: str | None) -> dict:
    return {"Cookie": f"encore_key={key}"} if key else {}


def page_routes(app) -> list[str]:
    return [r for r in get_routes(app) if not r.startswith(PAGE_PREFIXES)]


def store_media(settings) -> tuple[str, str]:
    """A real (tiny) WebM and JPEG in the data directory's blob store: (video sha256, frame sha256)."""
    blobs = BlobStore(settings.data_dir)
    frames = [np.full((160, 160, 3), 40 * i, np.uint8) for i in range(5)]
    return (blobs.put(video.VIDEOS, video.encode_video(frames, 10.0), video.VIDEO_SUFFIX),
            blobs.put(video.FRAMES, video.encode_jpeg(frames[2]), video.FRAME_SUFFIX))


def result(success: bool, text: str, media: tuple[str, str]) -> dict:
    video_sha, frame_sha = media
    return {"success": success, "exit_reason": "success" if success else "returned", "steps": 40, "sim_time": 0.5,
            "wall_time": 1.2, "calls": {"by_call": {"capture": 1, "log": 1}, "by_family": {"capture": 1, "log": 1},
                                        "limits": {"capture": 60, "log": 1000}},
            "error": text, "output": text + "\n",
            "trace": [{"i": 0, "call": "capture", "args": {"cam": "corner"}, "result": {"cam": "corner", "note": text},
                       "t_sim": 0.0, "step": 0, "ms": 20.0, "frame": frame_sha},
                      {"i": 1, "call": "move", "args": {"xyz": [0, 0.6, 0.2]}, "result": 0.001, "t_sim": 0.5,
                       "step": 40, "ms": 30.0},
                      {"i": 2, "call": "log", "args": {"message": text}, "result": None, "t_sim": 0.5, "step": 40}],
            "environment": {"versions": {"mujoco": "3.3.0"}, "jail": ["session", "seccomp"]},
            "timing": {"setup": 0.2, "physics": 0.3, "video": 0.1}, "video": video_sha}


def finish(sessions, count: int, text: str, media, success=lambda seed: seed % 2 == 0) -> None:
    for _ in range(count):
        job = queue.claim(sessions, "dash-worker", 30)
        assert job is not None
        assert queue.record_result(sessions, job, result(success(job.seed), text, media))


@pytest.fixture
def world(client, keys, sessions, settings):
    """Two versions of the agent's program; a finished development run of v2 (seed 51 succeeds, 52 fails)
    with a video and a captured frame each; then v2 frozen and its sealed band half done."""
    agent = auth(keys["agent"])
    v1 = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", json={"source": SOURCE}, headers=agent).json()
    v2 = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", json={"source": SOURCE_V2}, headers=agent).json()
    dev = client.post(f"{API}/versions/{v2['id']}/runs", json={"seeds": "51-52"}, headers=agent).json()
    media = store_media(settings)
    finish(sessions, 2, DEV_OUTPUT, media, success=lambda seed: seed == 51)
    assert client.post(f"{API}/versions/{v2['id']}/freeze", headers=agent).status_code == 200
    sealed = client.post(f"{API}/cells/{PICK_PLACE_CELL}/seal", headers=auth(keys["admin"])).json()
    finish(sessions, 25, MARKER, media)
    with transaction(sessions) as session:  # an agent session that developed the cell, as a runner leaves it
        agent = AgentSession(cell_id=PICK_PLACE_CELL, model="claude-sonnet-4-5", limits={}, state="done",
                             stop_reason="frozen", turns=2, output_tokens=120, frozen_version_id=v2["id"],
                             transcript=[{"role": "user", "content": [{"type": "text", "text": "the brief"}]},
                                         {"role": "assistant", "content": [{"type": "tool_use", "name": "freeze",
                                                                            "input": {"version": v2["id"]}}]}])
        session.add(agent)
        session.flush()
        agent_id = agent.id
    return {"v1": v1["id"], "v2": v2["id"], "dev": dev["id"], "sealed": sealed["id"], "video": media[0],
            "frame": media[1], "agent": agent_id}


def ids_for(world, run_id: int, seed: int, axis: str = "stock") -> dict:
    return {"cell_id": PICK_PLACE_CELL, "run_id": run_id, "version_id": world["v2"], "seed": seed,
            "task_id": "mw.pick-place", "axis": axis, "sha256": "0" * 64, "name": f"{world['frame']}.jpg",
            "session_id": world["agent"]}


# --- every page x every kind of caller ---------------------------------------------------------------
ADMIN_ONLY = {"/workers", "/jail"}
PUBLIC = {"/signin", "/static/{name}"}
TASK_WIDE = {"/", "/suites", "/cells", "/runs", "/agent-sessions", "/leaderboard"}  # scoped
ADMIN_MEDIA = {"/runs/{run_id}/episodes/{seed}/video.webm"}  # scene cameras: admins only


def expected(route: str, role: str) -> int:
    if route in PUBLIC:
        return 404 if route == "/static/{name}" else 200
    if route.startswith("/events/"):
        return {"anonymous": 401, "other": 404}.get(role, 200)
    if role == "anonymous":
        return 303
    if route in ADMIN_ONLY:
        return 200 if role == "admin" else 403
    if route in TASK_WIDE:
        return 200
    if route in ADMIN_MEDIA:
        return 200 if role == "admin" else 404
    if route == "/cells/{cell_id}/packs/{sha256}":
        return 404  # the agent's cell (K=0) has no packs; packs are tested below
    if route == "/tasks/{task_id}/axes/{axis}/start.png":
        return 404 if role == "other" else 202  # a placeholder while a worker renders it (tested below)
    if route.startswith("/cells/{cell_id}/trials"):
        return 404  # a predicate-judged cell has no trials nor their frames (a rig cell's: tests/test_trials.py)
    return 404 if role == "other" else 200


def test_every_page_for_admin_agent_other_agent_and_anonymous(client, keys, world):
    routes = page_routes(client.app)
    assert len(routes) >= 18, routes
    ids = ids_for(world, world["dev"], 51)
    for role in ("admin", "agent", "other", "anonymous"):
        for route in routes:
            client.cookies.clear()
            response = client.get(fill(route, ids), headers=cookie(keys.get(role)), follow_redirects=False)
            assert response.status_code == expected(route, role), (role, route, response.status_code,
                                                                   response.text[:300])
            if response.status_code == 303:
                assert response.headers["location"].startswith("/signin?next=/")
            if role == "other" and route not in TASK_WIDE | ADMIN_ONLY | PUBLIC:
                assert "development-output-line" not in response.text and "api.log(" not in response.text
            if response.headers.get("content-type", "").startswith("text/html"):
                assert "Content-Security-Policy" in response.headers
                assert "http://" not in re.sub(r'(href|src|action)="/[^"]*"', "", response.text).replace(
                    "http://www.w3.org", ""), route  # nothing fetched from elsewhere
    # what the agent sees is its own, and the other agent sees nothing of it in the lists
    mine = client.get("/cells", headers=cookie(keys["agent"])).text
    assert PICK_PLACE_CELL in mine and "mw.drawer-open.stock.k0" not in mine
    theirs = client.get("/runs", headers=cookie(keys["other"])).text
    assert f"run {world['dev']}" not in theirs and PICK_PLACE_CELL not in theirs
    assert PICK_PLACE_CELL in client.get("/cells", headers=cookie(keys["admin"])).text


def test_pages_show_the_development_run_its_episode_video_frames_and_diff(client, keys, world):
    agent, admin = cookie(keys["agent"]), cookie(keys["admin"])
    run = client.get(f"/runs/{world['dev']}", headers=agent).text
    assert 'data-seed="51"' in run and "2/2" in run and "finished" in run
    success, failure = '<span class="badge good">success</span>', '<span class="badge bad">failure</span>'
    assert success not in run and failure not in run and "successes" not in run  # development success: hidden
    shown = client.get(f"/runs/{world['dev']}", headers=admin).text
    assert success in shown and failure in shown
    episode = client.get(f"/runs/{world['dev']}/episodes/51", headers=agent).text
    assert "video.webm" not in episode and "Environment" not in episode  # scene camera, internals: admins only
    assert f'src="/runs/{world["dev"]}/episodes/51/video.webm"' in client.get(
        f"/runs/{world['dev']}/episodes/51", headers=admin).text
    assert f'/runs/{world["dev"]}/episodes/51/frames/{world["frame"]}.jpg' in episode
    assert "timeline" in episode and 'id="call-1"' in episode
    assert "development-output-line &lt;script&gt;" in episode and "<script>alert" not in episode  # escaped
    assert "Budget use" in episode and "capture" in episode
    assert client.get(f"/runs/{world['dev']}/episodes/51/video.webm", headers=agent).status_code == 404
    clip = client.get(f"/runs/{world['dev']}/episodes/51/video.webm", headers=admin)
    assert clip.status_code == 200 and clip.headers["content-type"] == "video/webm"
    assert clip.content[:4] == b"\x1a\x45\xdf\xa3"  # EBML: a WebM file
    frame = client.get(f"/runs/{world['dev']}/episodes/51/frames/{world['frame']}.jpg", headers=agent)
    assert frame.status_code == 200 and frame.content[:2] == b"\xff\xd8"
    assert client.get(f"/runs/{world['dev']}/episodes/51/frames/{'1' * 64}.jpg", headers=agent).status_code == 404
    version = client.get(f"/versions/{world['v2']}", headers=agent).text
    assert '<span class="k">def</span> <span class="f">run</span>' in version
    assert "Changes from v1" in version and 'class="dadd"' in version and world["v2"] and "frozen" in version
    cell = client.get(f"/cells/{PICK_PLACE_CELL}", headers=agent).text
    assert "25/50" in cell and "v2" in cell and "What this cell" in cell
    assert "Start a development run" not in cell  # frozen: no more development runs


def test_a_sealed_run_mid_band_shows_only_the_count_on_every_page(client, keys, world, settings):
    ids = ids_for(world, world["sealed"], 2, axis="none")  # start frames are rendered in the test above
    for role in ("admin", "agent", "other", "anonymous"):
        for route in page_routes(client.app):
            client.cookies.clear()
            response = client.get(fill(route, ids), headers=cookie(keys.get(role)), follow_redirects=False)
            body = response.text
            assert MARKER not in body, (role, route)
            assert '"success":true' not in body.replace(" ", ""), (role, route)
            assert '"exit_reason":"success"' not in body.replace(" ", ""), (role, route)
            if route.startswith("/runs/{run_id}/episodes/{seed}"):  # the episode, its video and frames
                assert response.status_code in (303, 404), (role, route)
    admin = cookie(keys["admin"])
    run = client.get(f"/runs/{world['sealed']}", headers=admin).text
    assert "25/50" in run and "sealed" in run and 'data-seed="' not in run and "badge good" not in run
    for page in (f"/cells/{PICK_PLACE_CELL}", "/runs", "/"):
        text = client.get(page, headers=admin).text
        assert "25/50" in text and MARKER not in text, page
    # after the band completes everything is released at once
    finish(client.app.state.sessions, 25, MARKER, (world["video"], world["frame"]))
    run = client.get(f"/runs/{world['sealed']}", headers=admin).text
    assert "50/50" in run and 'data-seed="2"' in run and "25</span> successes" in run
    episode = client.get(f"/runs/{world['sealed']}/episodes/2", headers=cookie(keys["agent"]))
    assert episode.status_code == 200 and MARKER in episode.text
    assert client.get(f"/runs/{world['sealed']}/episodes/2/video.webm", headers=admin).status_code == 200
    assert client.get(f"/runs/{world['sealed']}/episodes/2/video.webm", headers=cookie(keys["agent"])).status_code == 404
    board = client.get("/leaderboard", headers=admin).text
    assert "50.0%" in board and "<svg" in board and "25/50" in board


# --- live events ---------------------------------------------------------------------------------------
def events_of(text: str) -> list[tuple[str, dict]]:
    out = []
    for block in text.split("\n\n"):
        name = re.search(r"^event: (.*)$", block, re.M)
        data = re.search(r"^data: (.*)$", block, re.M)
        if name and data:
            out.append((name.group(1), json.loads(data.group(1))))
    return out


SSE = {"Accept": "text/event-stream"}


def test_events_stream_a_runs_progress_and_a_sealed_band_only_counts(client, keys, world):
    agent = {**cookie(keys["agent"]), **SSE}
    done = client.get(f"/events/runs/{world['dev']}", headers=agent)
    assert done.headers["content-type"].startswith("text/event-stream")
    (first, end) = events_of(done.text)
    assert first[0] == "run" and first[1]["state"] == "done" and len(first[1]["episodes"]) == 2 and end[0] == "end"
    assert client.get(f"/events/runs/{world['dev']}", headers={**cookie(keys["other"]), **SSE}).status_code == 404
    assert client.get(f"/events/runs/{world['dev']}", headers=SSE).status_code == 401

    client.app.state.events_poll_seconds, client.app.state.events_max_seconds = 0.05, 0.6
    mid = client.get(f"/events/runs/{world['sealed']}", headers=agent).text
    assert MARKER not in mid
    (only,) = [data for name, data in events_of(mid)]
    assert (only["finished"], only["total"], only["counts"], only["episodes"], only["successes"]) == (
        25, 50, {"finished": 25, "total": 50}, None, None)

    client.app.state.events_max_seconds = 30
    media = (world["video"], world["frame"])

    def work():
        for _ in range(5):
            time.sleep(0.15)
            finish(client.app.state.sessions, 5, MARKER, media)

    worker = threading.Thread(target=work)
    worker.start()
    streamed = events_of(client.get(f"/events/cells/{PICK_PLACE_CELL}", headers=agent).text)
    worker.join()
    runs = [data for name, data in streamed if name == "run"]
    assert streamed[-1][0] == "end" and len(runs) >= 3
    assert [r["finished"] for r in runs] == sorted(r["finished"] for r in runs) and runs[-1]["finished"] == 50
    for r in runs[:-1]:
        assert r["episodes"] is None and r["successes"] is None and set(r["counts"]) == {"finished", "total"}
    assert runs[-1]["state"] == "done" and runs[-1]["successes"] == 25 and len(runs[-1]["episodes"]) == 50


# --- signing in, forms -----------------------------------------------------------------------------------
def test_sign_in_sets_a_secure_cookie_and_sign_out_clears_it(client, keys, sessions):
    form = client.get("/signin?next=/cells")
    assert form.status_code == 200 and 'type="password"' in form.text and 'value="/cells"' in form.text
    bad = client.post("/signin", data={"key": "enc_nope_nope", "next": "/cells"}, follow_redirects=False)
    assert bad.status_code == 401 and "not valid" in bad.text and "set-cookie" not in bad.headers
    good = client.post("/signin", data={"key": keys["agent"], "next": "/cells"}, follow_redirects=False)
    assert good.status_code == 303 and good.headers["location"] == "/cells"
    set_cookie = good.headers["set-cookie"]
    assert set_cookie.startswith(f"encore_key={keys['agent']}") and "HttpOnly" in set_cookie
    assert "SameSite=strict" in set_cookie.replace("Strict", "strict") and "Path=/" in set_cookie
    assert "Secure" not in set_cookie  # plain http here
    assert PICK_PLACE_CELL in client.get("/cells").text  # the jar now holds the cookie
    out = client.post("/signout", follow_redirects=False)
    assert out.status_code == 303 and 'encore_key=""' in out.headers["set-cookie"]
    client.cookies.clear()
    assert client.get("/cells", follow_redirects=False).status_code == 303

    secure = client.post("https://testserver/signin", data={"key": keys["admin"], "next": "//evil.example/x"},
                         follow_redirects=False)
    assert secure.headers["location"] == "/" and "Secure" in secure.headers["set-cookie"]
    client.cookies.clear()
    foreign = client.post("/signin", data={"key": keys["admin"]}, headers={"Origin": "http://evil.example"})
    assert foreign.status_code == 403

    with transaction(sessions) as session:  # a revoked key's cookie is dropped and the page asks to sign in
        key = session.query(ApiKey).filter(ApiKey.prefix == keys["other"].split("_")[1]).one()
        key.revoked_at = datetime.now(timezone.utc)
    revoked = client.get("/", headers=cookie(keys["other"]), follow_redirects=False)
    assert revoked.status_code == 303 and 'encore_key=""' in revoked.headers.get("set-cookie", "")


def test_forms_start_a_run_freeze_and_seal_as_the_api_allows(client, keys):
    agent = cookie(keys["agent"])
    v1 = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", json={"source": SOURCE}, headers=auth(keys["agent"])).json()
    started = client.post(f"/cells/{PICK_PLACE_CELL}/runs", data={"version": v1["id"], "seeds": "51-53"}, headers=agent,
                          follow_redirects=False)
    assert started.status_code == 303
    run_id = int(started.headers["location"].rsplit("/", 1)[1])
    run = client.get(f"{API}/runs/{run_id}", headers=auth(keys["agent"])).json()
    assert run["seeds"] == [51, 52, 53] and run["kind"] == "dev"
    page = client.get(f"/runs/{run_id}", headers=agent).text
    assert "0/3" in page and f'data-events="/events/runs/{run_id}"' in page
    queued = client.get(f"/runs/{run_id}/episodes/52", headers=agent).text
    assert "reloads when it finishes" in queued and f'data-reload-when-seed="52"' in queued
    outside = client.post(f"/cells/{PICK_PLACE_CELL}/runs", data={"version": v1["id"], "seeds": "1-3"}, headers=agent)
    assert outside.status_code == 422 and "outside the development band" in outside.text
    theirs = client.post(f"/cells/{PICK_PLACE_CELL}/runs", data={"version": v1["id"]}, headers=cookie(keys["other"]))
    assert theirs.status_code == 404
    assert client.post(f"/cells/{PICK_PLACE_CELL}/seal", headers=agent).status_code == 403
    frozen = client.post(f"/versions/{v1['id']}/freeze", headers=agent, follow_redirects=False)
    assert frozen.status_code == 303
    assert client.get(f"{API}/cells/{PICK_PLACE_CELL}", headers=auth(keys["agent"])).json()["frozen_version"] == v1["id"]
    sealed = client.post(f"/cells/{PICK_PLACE_CELL}/seal", headers=cookie(keys["admin"]), follow_redirects=False)
    assert sealed.status_code == 303
    assert "0/50" in client.get(sealed.headers["location"], headers=cookie(keys["admin"])).text


# --- packs and start frames ------------------------------------------------------------------------------
def test_a_pack_page_shows_keyframes_events_plots_and_strips_in_scope(client, keys, pick_place_demos, job_done):
    uploaded = client.post(f"{API}/tasks/mw.pick-place/demonstrations", content=pick_place_demos.read_bytes(),
                           headers={**auth(keys["admin"]), "Content-Type": "application/x-hdf5"})
    assert job_done(uploaded, keys["admin"])["state"] == "done"
    (pack,) = [p for p in client.get(f"{API}/cells/{PACK_CELL}/packs", headers=auth(keys["admin"])).json()
               if p["position"] == 0]
    response = client.get(f"/cells/{PACK_CELL}/packs/{pack['sha256']}", headers=cookie(keys["admin"]))
    assert response.status_code == 200
    text = response.text
    for needle in ("Keyframes", "Gripper events", "end-effector position", "jaw width", "Frame strips", "<svg",
                   f"/api/v1/cells/{PACK_CELL}/packs/{pack['sha256']}/files/keyframes/"):
        assert needle in text, needle
    image = re.search(r'src="(/api/v1/cells/[^"]+/files/keyframes/[^"]+\.png)"', text).group(1)
    assert client.get(image, headers=cookie(keys["admin"])).content[:4] == b"\x89PNG"
    for key in (keys["agent"], keys["other"]):
        assert client.get(f"/cells/{PACK_CELL}/packs/{pack['sha256']}", headers=cookie(key)).status_code == 404
    assert pack["sha256"][:16] in client.get(f"/cells/{PACK_CELL}", headers=cookie(keys["admin"])).text


def test_start_frames_are_rendered_once_per_task_and_axis_by_a_worker_within_scope(client, keys, settings, run_jobs,
                                                                                  sessions):
    first = client.get("/tasks/mw.pick-place/axes/pos/start.png", headers=cookie(keys["admin"]))
    assert first.status_code == 202 and first.headers["content-type"].startswith("image/svg+xml")  # a placeholder
    again = client.get("/tasks/mw.pick-place/axes/stock/start.png", headers=cookie(keys["admin"]))
    assert again.status_code == 202
    assert run_jobs() == 1  # one start_frames job for the task, whichever axis asked, rendered in a worker
    with sessions() as session:
        job = session.scalars(select(Job).where(Job.kind == "start_frames")).one()
        assert job.state == "done" and job.result["worker"]["name"] == "test-worker"  # who rendered them
    shown = client.get(f"/api/v1/jobs/{job.id}", headers=auth(keys["admin"])).json()
    assert shown["result"]["rendered"] and shown["worker"]["name"] == "test-worker"
    png = client.get("/tasks/mw.pick-place/axes/pos/start.png", headers=cookie(keys["admin"]))
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
    import cv2

    image = cv2.imdecode(np.frombuffer(png.content, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (256, 256, 3) and image.std() > 10
    cached = list((settings.data_dir / "start-frames").glob("mw.pick-place.*.png"))
    assert {p.name.split(".")[2] for p in cached} == {"stock", "pos"}  # both axes in one render
    started = time.monotonic()
    assert client.get("/tasks/mw.pick-place/axes/stock/start.png", headers=cookie(keys["agent"])).status_code == 200
    assert time.monotonic() - started < 1.0  # from the cache
    assert client.get("/tasks/mw.pick-place/axes/pos/start.png", headers=cookie(keys["agent"])).status_code == 404
    assert client.get("/tasks/mw.pick-place/axes/stock/start.png", headers=cookie(keys["other"])).status_code == 404
    suites = client.get("/suites", headers=cookie(keys["agent"])).text
    assert "/tasks/mw.pick-place/axes/stock/start.png" in suites and "/axes/pos/" not in suites


# --- the worker's recording ----------------------------------------------------------------------------
def test_the_worker_records_a_playable_video_and_the_captured_frames(tmp_path, example_source):
    import cv2

    from tests.conftest import episode_spec
    from worker.episode import EpisodeRunner

    store = BlobStore(tmp_path)
    runner = EpisodeRunner(media=store)
    try:
        res = runner.run(episode_spec(example_source, seed=51))
        sha256, seconds = runner.store_video()  # after the result, as the worker does
    finally:
        runner.close()
    assert res.success and res.exit_reason == "returned" and sha256 and seconds > 0 and res.timing["video"] > 0
    path = store.path(video.VIDEOS, sha256, video.VIDEO_SUFFIX)
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    expected_frames = res.steps // 16 + 2  # every 16th step (0.2 s), the first and the last
    assert abs(len(frames) - expected_frames) <= 1 and frames[0].shape == (160, 160, 3)
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(5.0)
    captures = [e for e in res.trace if e["call"] == "capture"]
    assert captures and all(store.path(video.FRAMES, e["frame"], video.FRAME_SUFFIX).exists() for e in captures)
    assert not np.array_equal(frames[0], frames[-1])  # the arm moved


def test_the_workers_page_shows_leases_and_failures_but_nothing_per_episode_of_a_sealed_band(client, keys, sessions,
                                                                                          settings):
    agent = auth(keys["agent"])
    version = client.post(f"{API}/cells/{PICK_PLACE_CELL}/versions", json={"source": SOURCE}, headers=agent).json()
    client.post(f"{API}/versions/{version['id']}/runs", json={"seeds": [51]}, headers=agent)
    queue.register_worker(sessions, "w1", 4242, {"jail": ["session", "seccomp"]})
    assert queue.record_infra_failure(sessions, queue.claim(sessions, "w1", 30), "dev-infra-boom", 3)
    assert queue.record_result(sessions, queue.claim(sessions, "w1", 30), result(True, "ok", store_media(settings)))
    client.post(f"{API}/versions/{version['id']}/freeze", headers=agent)
    client.post(f"{API}/cells/{PICK_PLACE_CELL}/seal", headers=auth(keys["admin"]))
    failed = queue.claim(sessions, "w1", 30)
    assert queue.record_infra_failure(sessions, failed, "sealed-infra-secret", 3)
    retried = queue.claim(sessions, "w1", 30)
    assert (retried.kind, retried.seed, retried.attempt) == ("sealed", failed.seed, 2)

    text = client.get("/workers", headers=cookie(keys["admin"])).text
    assert "w1" in text and "4242" in text and "session + seccomp" in text and "dev-infra-boom" in text
    assert "sealed-infra-secret" not in text and "so far" not in text  # not even how many failed, until released
    assert "attempt 2" not in text and "(sealed band)" in text and f"seed {failed.seed}" not in text
    assert client.get("/workers", headers=cookie(keys["agent"])).status_code == 403
    assert client.get("/workers", follow_redirects=False).status_code == 303
