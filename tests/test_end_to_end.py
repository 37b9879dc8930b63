"""`encore serve` with real worker processes, driven through the CLI as a user would."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
import uuid

import httpx
import pytest

from tests.conftest import EXAMPLES, PG_SKIP, PICK_PLACE_CELL, create_postgres_schema, drop_postgres_schema

pytestmark = pytest.mark.e2e


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def encore(*args, env, check=True) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "server.cli.main", *args], env=env, capture_output=True,
                            text=True, timeout=300)
    if check and result.returncode != 0:
        raise AssertionError(f"encore {' '.join(args)} failed ({result.returncode}): {result.stderr}")
    return result


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def server(request, tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp(f"serve-{request.param}")
    env = {**os.environ, "ENCORE_DATA_DIR": str(tmp_path / "data")}
    env.pop("ENCORE_DATABASE_URL", None)
    schema = None
    if request.param == "postgresql":
        if PG_SKIP:
            pytest.skip(PG_SKIP)
        schema = f"encore_e2e_{uuid.uuid4().hex[:8]}"
        env["ENCORE_DATABASE_URL"] = create_postgres_schema(schema)
    port = free_port()
    log = open(tmp_path / "serve.log", "w")
    process = subprocess.Popen([sys.executable, "-m", "server.cli.main", "serve", "--port", str(port),
                                "--workers", "2"], env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        _wait_until_up(url, process, tmp_path / "serve.log")
        env["ENCORE_URL"] = url
        env["ENCORE_KEY"] = (tmp_path / "data" / "admin.key").read_text().strip()
        yield env
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(30)
        except subprocess.TimeoutExpired:
            process.kill()
        log.close()
        if schema:
            drop_postgres_schema(schema)
    assert process.returncode == 0, (tmp_path / "serve.log").read_text()[-3000:]


def _wait_until_up(url, process, log_path, timeout=90):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise AssertionError("encore serve exited:\n" + log_path.read_text()[-3000:])
        try:
            if httpx.get(f"{url}/api/v1/health", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.3)
    raise AssertionError("encore serve did not come up:\n" + log_path.read_text()[-3000:])


def test_an_agent_submits_the_example_and_sees_metaworld_judge_it(server):
    agent_key = encore("keys", "create", "--role", "agent", "--cell", PICK_PLACE_CELL, env=server).stdout.strip()
    agent = {**server, "ENCORE_KEY": agent_key}

    cells = json.loads(encore("cells", "--json", env=agent).stdout)
    assert [c["id"] for c in cells] == [PICK_PLACE_CELL]

    version = json.loads(encore("submit", str(EXAMPLES / "metaworld_pick_place.py"), "--cell", PICK_PLACE_CELL,
                                "--json", env=agent).stdout)
    waited = encore("dev-run", str(version["id"]), "--seeds", "51-53", "--wait", "--json", env=agent)
    run = json.loads(waited.stdout)
    assert "3/3 episodes" in waited.stderr  # the progress bar
    assert run["state"] == "done" and [e["seed"] for e in run["episodes"]] == [51, 52, 53]
    assert run["successes"] >= 1
    for e in run["episodes"]:
        assert e["state"] == "done" and e["calls"]["by_family"]["motion"] > 0
        assert e["exit_reason"] in ("success", "returned", "horizon")

    detail = json.loads(encore("show", "episode", str(run["id"]), "51", "--json", env=agent).stdout)
    assert detail["trace"][0]["call"] == "capture" and detail["environment"]["versions"]["metaworld"] == "3.1.1"

    shown = json.loads(encore("show", "run", str(run["id"]), "--json", env=server).stdout)
    assert shown["successes"] == run["successes"]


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
