"""The development loop end to end: `encore serve`, the real anthropic SDK pointed at a local fake of
the Messages API playing a scripted agent (read the pack, analyse it, submit a failing program, read
the failure, submit a fixed one, run it, freeze it), and the MCP server through the SDK's own client."""

from __future__ import annotations

import asyncio
import json
import sys

import httpx
import pytest

from tests.conftest import EXAMPLES
from tests.fake_anthropic import INPUT_TOKENS, OUTPUT_TOKENS, FakeMessagesAPI, last_result, last_version, tool_use
from tests.live import LiveServer, encore, wait_for_job

pytestmark = pytest.mark.e2e
CELL = "mw.pick-place.stock.k1"
FAILING = "def run(api):\n    api.capture('corner')\n    raise RuntimeError('no puck found')\n"
EXAMPLE = (EXAMPLES / "metaworld_pick_place.py").read_text()
ANALYSIS = ("import json\npack = json.load(open('pack_0/pack.json'))\n"
            "print('keyframes', [k['t'] for k in pack['keyframes']])\n")

SCRIPT = [
    lambda body: tool_use("list_pack_files", {}, "0"),
    lambda body: tool_use("read_pack_file", {"pack": 0, "path": "events.json"}, "1"),
    lambda body: tool_use("run_analysis", {"code": ANALYSIS}, "2"),
    lambda body: tool_use("submit_program", {"source": FAILING}, "3"),
    lambda body: tool_use("run_development", {"version": last_version(body), "seeds": "51"}, "4"),
    lambda body: tool_use("submit_program", {"source": (EXAMPLES / "metaworld_pick_place.py").read_text()}, "5"),
    lambda body: tool_use("run_development", {"version": last_version(body), "seeds": "51-52"}, "6"),
    lambda body: tool_use("freeze", {"version": json.loads(last_result(body))["version"]}, "7"),
]


@pytest.fixture(scope="module")
def fake():
    with FakeMessagesAPI(SCRIPT) as api:
        yield api


@pytest.fixture(scope="module")
def server(tmp_path_factory, fake, pick_place_demos):
    live = LiveServer(tmp_path_factory.mktemp("agents"), ANTHROPIC_API_KEY="sk-ant-fake-key",
                      ANTHROPIC_BASE_URL=fake.url, ENCORE_AGENT_CONCURRENCY="1").start()
    try:
        uploaded = httpx.post(f"{live.url}/api/v1/tasks/mw.pick-place/demonstrations",
                              content=pick_place_demos.read_bytes(), timeout=120,
                              headers={"Authorization": f"Bearer {live.env['ENCORE_KEY']}",
                                       "content-type": "application/x-hdf5"})
        job = wait_for_job(live.url, live.env["ENCORE_KEY"], uploaded)
        assert job["state"] == "done", job
        yield live.env
    finally:
        live.stop()


@pytest.fixture(scope="module")
def developed(server, fake):
    result = encore("develop", CELL, "--model", "claude-sonnet-4-5-test", "--wait", "--json", env=server)
    return json.loads(result.stdout)


def api(server, path, key=None):
    response = httpx.get(f"{server['ENCORE_URL']}/api/v1{path}", timeout=30,
                         headers={"Authorization": f"Bearer {key or server['ENCORE_KEY']}"})
    return response


def test_the_agent_froze_the_fixed_program(developed, server):
    assert developed["state"] == "done" and developed["stop_reason"] == "frozen", developed
    versions = api(server, f"/cells/{CELL}/versions").json()
    assert [v["number"] for v in versions] == [1, 2]
    cell = api(server, f"/cells/{CELL}").json()
    assert cell["frozen_version"] == versions[1]["id"] == developed["frozen_version"]
    runs = api(server, f"/runs?cell={CELL}").json()
    assert sorted(r["total"] for r in runs) == [1, 2]
    assert developed["versions_submitted"] == 2 and developed["dev_episodes"] == 3


def test_what_the_agent_was_told(developed, fake):
    calls = [r for r in fake.requests if not r.get("overloaded")]
    assert fake.requests[0] == {"overloaded": True}  # answered 529; the SDK retried
    # the key from the environment, sent the way this SDK version sends it
    assert all("sk-ant-fake-key" in (h.get("x-api-key", "") + h.get("authorization", "")) and "anthropic-version" in h
               for h in fake.headers)
    first = calls[0]
    assert {t["name"] for t in first["tools"]} == {"read_brief", "list_pack_files", "read_pack_file", "run_analysis",
                                                   "submit_program", "run_development", "read_frame", "freeze"}
    brief = first["messages"][0]["content"]
    assert f"# Cell {CELL}" in brief and "pack 0: full" in brief and "verify its own outcome" in brief
    results = [last_result(r) for r in calls[1:]]
    assert "pack 0 (full" in results[0] and "events.json" in results[0]
    assert '"kind": "close"' in results[1]
    assert "keyframes [0," in results[2]
    failing_run = json.loads(results[4])
    (episode,) = failing_run["episodes"]
    assert episode["ended"] == "run() raised" and "RuntimeError: no puck found" in episode["error"]
    fixed_run = json.loads(results[6])
    assert len(fixed_run["episodes"]) == 2
    assert all("success" not in json.dumps(e) for e in fixed_run["episodes"])  # uninterpreted
    assert "budget" in brief and "You are not told whether a development episode succeeded" in brief


def test_the_transcript_and_the_cost_are_stored(developed, server):
    detail = api(server, f"/agent-sessions/{developed['id']}").json()
    roles = [m["role"] for m in detail["transcript"]]
    assert roles == ["user"] + ["assistant", "user"] * 8
    assert detail["turns"] == 8 and detail["tool_calls"] == 8
    assert detail["input_tokens"] == 8 * INPUT_TOKENS and detail["output_tokens"] == 8 * OUTPUT_TOKENS
    assert detail["cost_usd"] == pytest.approx((8 * INPUT_TOKENS * 3.0 + 8 * OUTPUT_TOKENS * 15.0) / 1e6)
    tool_calls = [b for m in detail["transcript"] for b in m["content"] if b.get("type") == "tool_use"]
    assert [c["name"] for c in tool_calls][-1] == "freeze"
    board = api(server, "/leaderboard").json()
    (row,) = [c for c in board["cells"] if c["cell"] == CELL]
    assert row["output_tokens"] == 8 * OUTPUT_TOKENS and row["agent_hours"] > 0 and row["versions"] == 2


def test_the_session_key_is_revoked_and_agents_cannot_start_sessions(developed, server):
    keys = api(server, "/keys").json()
    (session_key,) = [k for k in keys if k["name"] == f"agent session {developed['id']}"]
    assert session_key["revoked"] and session_key["cells"] == [CELL]
    agent_key = encore("keys", "create", "--role", "agent", "--cell", CELL, env=server).stdout.strip()
    refused = httpx.post(f"{server['ENCORE_URL']}/api/v1/cells/{CELL}/agent-sessions", json={"model": "m"},
                         headers={"Authorization": f"Bearer {agent_key}"})
    assert refused.status_code == 403


def test_the_mcp_server_serves_the_same_tools_scoped_to_the_cell(server):
    from mcp import Client

    from server.agents.mcp_server import build

    key = encore("keys", "create", "--role", "agent", "--cell", "mw.pick-place.stock.k3", env=server).stdout.strip()

    async def session():
        async with Client(build(server["ENCORE_URL"], key=key)) as client:
            tools = await client.list_tools()
            brief = await client.call_tool("read_brief", {})
            files = await client.call_tool("list_pack_files", {})
            analysis = await client.call_tool("run_analysis", {"code": "import os\nprint(sorted(os.listdir('.')))"})
            image = await client.call_tool("read_pack_file", {"pack": 0, "path": "keyframes/t0000_corner.png"})
            escape = await client.call_tool("run_analysis", {"code": "print(open('/etc/passwd').read())"})
            submitted = await client.call_tool("submit_program", {"source": EXAMPLE})
            version = json.loads(submitted.content[0].text)["version"]
            developed = await client.call_tool("run_development", {"version": version, "seeds": "51"})
            run = json.loads(developed.content[0].text)
            capture = next(t for t in run["episodes"][0]["trace"] if t["call"] == "capture")
            frame = await client.call_tool("read_frame", {"run": run["run"], "seed": 51, "frame": capture["frame"]})
            return tools, brief, files, analysis, image, escape, developed, frame

    tools, brief, files, analysis, image, escape, developed, frame = asyncio.run(session())
    assert len(tools.tools) == 8
    assert "success" not in developed.content[0].text  # the example succeeds; the agent is not told
    assert frame.content[0].type == "image" and frame.content[0].mime_type == "image/jpeg"
    assert "# Cell mw.pick-place.stock.k3" in brief.content[0].text
    assert "pack 2" in files.content[0].text
    assert "['pack_0', 'pack_1', 'pack_2']" in analysis.content[0].text
    assert image.content[0].type == "image" and image.content[0].mime_type == "image/png"
    assert ("PermissionError" in escape.content[0].text or "FileNotFoundError" in escape.content[0].text)
    assert "root:" not in escape.content[0].text


def test_the_mcp_server_over_stdio_and_a_key_of_another_cell(server):
    from mcp import Client, StdioServerParameters

    key = encore("keys", "create", "--role", "agent", "--cell", "mw.drawer-open.stock.k0", env=server).stdout.strip()
    parameters = StdioServerParameters(command=sys.executable, args=["-m", "server.cli.main", "mcp", "--cell", CELL],
                                       env={**server, "ENCORE_KEY": key})

    async def session():
        async with Client(parameters) as client:
            tools = await client.list_tools()
            denied = await client.call_tool("read_brief", {})
            return tools, denied

    tools, denied = asyncio.run(session())
    assert len(tools.tools) == 8
    assert "this key has mw.drawer-open.stock.k0" in denied.content[0].text


def test_the_dashboard_shows_the_session_and_its_transcript(developed, server):
    cookies = {"encore_key": server["ENCORE_KEY"]}
    page = httpx.get(f"{server['ENCORE_URL']}/agent-sessions/{developed['id']}", cookies=cookies, timeout=30)
    assert page.status_code == 200
    assert "calls <code>run_analysis</code>" in page.text and "frozen" in page.text and "0.0" in page.text
    cell = httpx.get(f"{server['ENCORE_URL']}/cells/{CELL}", cookies=cookies, timeout=30)
    assert f"/agent-sessions/{developed['id']}" in cell.text
    listing = httpx.get(f"{server['ENCORE_URL']}/agent-sessions", cookies=cookies, timeout=30)
    assert CELL in listing.text


def test_an_admin_starts_an_agent_from_the_dashboard(server):
    cookies = {"encore_key": server["ENCORE_KEY"]}
    cell = "mw.drawer-open.stock.k0"
    page = httpx.get(f"{server['ENCORE_URL']}/cells/{cell}", cookies=cookies, timeout=30)
    assert "Start a fresh agent" in page.text
    started = httpx.post(f"{server['ENCORE_URL']}/cells/{cell}/agent-sessions", cookies=cookies, timeout=30,
                         data={"model": "claude-sonnet-4-5-test", "max_dev_episodes": "5", "max_versions": "2"})
    assert started.status_code == 303 and started.headers["location"].startswith("/agent-sessions/")
    session_id = int(started.headers["location"].rsplit("/", 1)[1])
    stop = httpx.post(f"{server['ENCORE_URL']}/api/v1/agent-sessions/{session_id}/stop", timeout=30,
                      headers={"Authorization": f"Bearer {server['ENCORE_KEY']}"})
    assert stop.status_code in (200, 409)  # stopped, or it already ended
    session = api(server, f"/agent-sessions/{session_id}").json()
    assert session["limits"]["max_dev_episodes"] == 5 and session["cell"] == cell


def test_a_campaign_develops_cells_seals_them_and_prints_the_leaderboard(server):
    used_before = api(server, "/cells/mw.pick-place.stock.k3").json()["development"]["episodes"]["used"]  # by MCP's test
    result = encore("campaign", "--suite", "metaworld", "--tasks", "mw.pick-place", "--axes", "stock",
                    "--arms", "k0,k3", "--model", "claude-sonnet-4-5-test", "--concurrency", "2", "--dev-episodes", "40",
                    "--dev-versions", "5", "--json", env=server)
    board = json.loads(result.stdout)
    rows = {c["cell"]: c for c in board["cells"]}
    for cell in ("mw.pick-place.stock.k0", "mw.pick-place.stock.k3"):
        assert rows[cell]["sealed_state"] == "released" and rows[cell]["episodes"] == 50
        assert rows[cell]["output_tokens"] == 8 * OUTPUT_TOKENS
    assert "developing 2 cells, 2 at a time" in result.stderr and "sealing 2 frozen cells" in result.stderr
    budget = api(server, "/cells/mw.pick-place.stock.k3").json()["development"]  # the campaign's budget, per cell
    assert budget["episodes"]["budget"] == 40 and budget["versions"]["budget"] == 5 and budget["episodes"]["used"] == used_before + 3
    assert any(p["arm"] == "k0" and p["versus"] == "k3" for p in board["paired"])
