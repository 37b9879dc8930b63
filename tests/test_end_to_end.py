"""`encore serve` with real worker processes, driven through the CLI as a user would."""

import json
import os
import uuid

import httpx
import pytest

from tests.conftest import EXAMPLES, PG_SKIP, PICK_PLACE_CELL, create_postgres_schema, drop_postgres_schema
from tests.live import LiveServer, encore

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def server(request, tmp_path_factory):
    schema = None
    if request.param == "postgresql":
        if PG_SKIP:
            pytest.skip(PG_SKIP)
        schema = f"encore_e2e_{uuid.uuid4().hex[:8]}"
    live = LiveServer(tmp_path_factory.mktemp(f"serve-{request.param}"),
                      create_postgres_schema(schema) if schema else None).start()
    try:
        yield live.env
    finally:
        status = live.stop()
        if schema:
            drop_postgres_schema(schema)
    assert status == 0, live.log()


def test_an_agent_submits_the_example_and_sees_metaworld_judge_it(server, tmp_path):
    """The README's walkthrough, on a server that already holds other versions: the agent names its
    version as submit printed it, and sees what happened but not whether it succeeded; an admin does."""
    other = tmp_path / "other.py"
    other.write_text("def run(api):\n    api.eef()\n")
    encore("submit", str(other), "--cell", PICK_PLACE_CELL, env=server)  # version 1 of the cell: not the agent's
    agent_key = encore("keys", "create", "--role", "agent", "--cell", PICK_PLACE_CELL, env=server).stdout.strip()
    agent = {**server, "ENCORE_KEY": agent_key}

    cells = json.loads(encore("cells", "--json", env=agent).stdout)
    assert [c["id"] for c in cells] == [PICK_PLACE_CELL]

    ref = encore("submit", str(EXAMPLES / "metaworld_pick_place.py"), "--cell", PICK_PLACE_CELL, env=agent).stdout.strip()
    assert ref == f"{PICK_PLACE_CELL}@2"
    waited = encore("dev-run", ref, "--seeds", "51-53", "--wait", "--json", env=agent)
    run = json.loads(waited.stdout)
    assert "3/3 episodes" in waited.stderr and "successes" not in waited.stderr  # the progress bar
    assert run["state"] == "done" and [e["seed"] for e in run["episodes"]] == [51, 52, 53]
    assert run["successes"] is None and '"success": true' not in waited.stdout
    for e in run["episodes"]:
        assert e["state"] == "done" and e["calls"]["by_family"]["motion"] > 0 and e["success"] is None
        assert e["exit_reason"] in ("returned", "horizon")
    printed = encore("dev-run", ref, "--seeds", "51", "--wait", env=agent).stdout
    assert "success" not in printed.lower() and "EXIT_REASON" in printed

    detail = json.loads(encore("show", "episode", str(run["id"]), "51", "--json", env=agent).stdout)
    assert detail["trace"][0]["call"] == "capture" and detail["environment"] is None and detail["success"] is None
    frame = detail["trace"][0]["frame"]
    fetched = httpx.get(f"{server['ENCORE_URL']}/api/v1/runs/{run['id']}/episodes/51/frames/{frame}", timeout=30,
                        headers={"Authorization": f"Bearer {agent_key}"})
    assert fetched.status_code == 200 and fetched.content[:2] == b"\xff\xd8"
    left = json.loads(encore("development", PICK_PLACE_CELL, "--json", env=agent).stdout)
    assert left["episodes"]["used"] == 4 and left["versions"]["used"] == 2

    shown = json.loads(encore("show", "run", str(run["id"]), "--json", env=server).stdout)
    assert shown["successes"] >= 1 and shown["episodes"][0]["success"] is not None
    assert json.loads(encore("show", "episode", str(run["id"]), "51", "--json", env=server).stdout)[
        "environment"]["versions"]["metaworld"] == "3.1.1"


def test_an_escape_attempt_through_the_api_is_contained_and_reported(server, tmp_path):
    program = tmp_path / "escape.py"
    program.write_text("import numpy as np\n\ndef run(api):\n    np.lib.npyio.os.system('touch /tmp/escaped')\n")
    version = json.loads(encore("submit", str(program), "--cell", PICK_PLACE_CELL, "--json", env=server).stdout)
    run = json.loads(encore("dev-run", str(version["id"]), "--seeds", "51", "--wait", "--json", env=server).stdout)
    (episode,) = run["episodes"]
    assert episode["exit_reason"] == "jail_violation" and episode["success"] is False
    assert not os.path.exists("/tmp/escaped")
    refused = tmp_path / "refused.py"
    refused.write_text("import os\n\ndef run(api):\n    os.system('true')\n    return api.done\n")
    result = encore("submit", str(refused), "--cell", PICK_PLACE_CELL, env=server, check=False)
    assert result.returncode == 1 and 'line 1, column 1: import of "os"' in result.stderr
    assert "line 5, column 12: reading \"done\"" in result.stderr


def test_the_cli_reports_bad_input_clearly(server, tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def run(api):\n    return (\n")
    result = encore("submit", str(bad), "--cell", PICK_PLACE_CELL, env=server, check=False)
    assert result.returncode == 1 and "422" in result.stderr and "line 2" in result.stderr
    result = encore("dev-run", "12345", "--seeds", "51", env=server, check=False)
    assert result.returncode == 1 and "version 12345 not found" in result.stderr
    result = encore("cells", env={**server, "ENCORE_KEY": "enc_bad_key"}, check=False)
    assert result.returncode == 1 and "401" in result.stderr


def test_an_admin_adds_demonstrations_and_the_cli_waits_for_the_workers_job(server, pick_place_demos):
    """`encore demos add` queues an ingest job; a worker distils it while the CLI shows the job's stage."""
    added = encore("demos", "add", str(pick_place_demos), "--task", "mw.pick-place", env=server)
    assert "3 demonstrations of mw.pick-place" in added.stdout, added.stdout
    assert "mw.pick-place.stock.k3" in added.stdout and "2/2 stages" in added.stderr
    packs = json.loads(encore("packs", "list", "mw.pick-place.stock.k3", "--json", env=server).stdout)
    assert len(packs) == 3
