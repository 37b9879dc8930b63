"""Property-based fuzzing of the HTTP API (schemathesis) against a live `encore serve`, as an admin and
as an agent: no request may get a 5xx, a status code its operation does not declare, a body that does not
match the declared schema, or a content type it does not declare. Bounded in examples (ENCORE_FUZZ_EXAMPLES,
default 20 per operation and key) and derandomized, so that CI runs the same cases in well under two minutes."""

from __future__ import annotations

import os

import httpx
import pytest
import schemathesis
from schemathesis import GenerationMode
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from schemathesis.checks import (content_type_conformance, not_a_server_error, response_schema_conformance,
                                 status_code_conformance)

from tests.conftest import PICK_PLACE_CELL
from tests.live import LiveServer, encore

pytestmark = pytest.mark.e2e
EXAMPLES = int(os.environ.get("ENCORE_FUZZ_EXAMPLES", "20"))
CHECKS = (not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance)
# Demonstration uploads: random bytes, and bytes that start like an HDF5 file (then are not one).
schemathesis.openapi.media_type("application/x-hdf5", st.binary(max_size=256) | st.binary(max_size=256).map(
    lambda tail: b"\x89HDF\r\n\x1a\n" + tail))


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    # No workers and no agent runner: what is queued stays queued; the API is what is fuzzed.
    server = LiveServer(tmp_path_factory.mktemp("fuzz"), workers=0, ENCORE_AGENT_CONCURRENCY="0").start()
    try:
        agent = encore("keys", "create", "--role", "agent", "--cell", PICK_PLACE_CELL, env=server.env).stdout.strip()
        headers = {"Authorization": f"Bearer {agent}"}
        version = httpx.post(f"{server.url}/api/v1/cells/{PICK_PLACE_CELL}/versions", headers=headers, timeout=30,
                             json={"source": "def run(api):\n    api.eef()\n"})
        assert version.status_code == 201, version.text
        yield {"url": server.url, "keys": {"admin": server.env["ENCORE_KEY"], "agent": agent}}
    finally:
        server.stop()


def test_the_api_keeps_its_contract(live):
    """Every operation, with generated requests; each sent with either kind of key. (schemathesis's own
    pytest plugin does not load under pytest 9, so hypothesis drives its strategies here.)"""
    schema = schemathesis.openapi.from_url(f"{live['url']}/openapi.json")
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) > 25
    failures = []
    for operation in operations:
        try:
            _fuzz(operation, live)
        except (Exception, BaseExceptionGroup) as exc:  # noqa: BLE001 (collected, then reported together)
            failures.append(f"{operation.method.upper()} {operation.path}: {exc}")
    assert not failures, "\n\n".join(failures)


KNOWN = {"cell_id": PICK_PLACE_CELL, "version": f"{PICK_PLACE_CELL}@1", "task_id": "mw.pick-place"}


def _strategy(operation):
    """Valid requests, invalid ones (negative mode), and valid ones naming things that exist, so that
    generated bodies reach the services and not only a 404."""
    names = {p.name for p in operation.path_parameters}
    known = {name: value for name, value in KNOWN.items() if name in names}
    strategies = [operation.as_strategy(), operation.as_strategy(GenerationMode.NEGATIVE)]
    if known and not operation.path.endswith(("/freeze", "/seal")):  # those would end development for the rest
        strategies.append(operation.as_strategy(path_parameters=known))
    return st.one_of(strategies)


def _fuzz(operation, live) -> None:
    @given(_strategy(operation))
    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
    def check(case):
        for role in ("admin", "agent"):  # each generated request, with either kind of key
            response = case.call(headers={"Authorization": f"Bearer {live['keys'][role]}"}, timeout=30)
            case.validate_response(response, checks=CHECKS)

    check()
