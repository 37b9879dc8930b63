"""Numbers no database can hold, and negative ones, are the caller's mistake on every route that takes an
integer (path, query or form; API and dashboard; admin and agent keys): a 4xx with a JSON detail, never a
500. And an error no route expected is a JSON 500 that shows no traceback."""

from __future__ import annotations

import re

import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient

from server.app import create_app
from server.dependencies import SessionDep
from core.models.runs import Run
from tests.conftest import PICK_PLACE_CELL, auth

BAD = [2**63, -1, 2**70]
VALID = {"cell_id": PICK_PLACE_CELL, "task_id": "mw.pick-place", "axis": "stock", "sha256": "0" * 64,
         "name": "x.jpg", "path": "pack.json"}


def routes(app):
    """(method, full path, route) of every route, those of included routers too."""
    def walk(items, prefix=""):
        for route in items:
            if hasattr(route, "original_router"):  # how this FastAPI version keeps an included router
                yield from walk(route.original_router.routes, prefix + route.include_context.prefix)
            elif isinstance(route, APIRoute):
                for method in route.methods:
                    yield method, prefix + route.path, route
    return list(walk(app.routes))


def numeric(fields) -> list[str]:
    return [f.name for f in fields if f.field_info.annotation is int or f.name in ("version", "version_id")]


def cases(app):
    """One request per integer parameter of each route and bad value: (method, url, form, what)."""
    found = []
    for method, path, route in routes(app):
        names = set(re.findall(r"\{(\w+)", path))
        ints = numeric(route.dependant.path_params)
        good = {n: VALID.get(n, "1") for n in names}
        fill = lambda values: re.sub(r"\{(\w+)(:path)?\}", lambda m: str(values[m.group(1)]), path)
        for value in BAD:
            found += [(method, fill({**good, name: value}), None, f"{path} {name}={value}") for name in ints]
            found += [(method, f"{fill(good)}?{name}={value}", None, f"{path} ?{name}={value}")
                      for name in numeric(route.dependant.query_params)]
            form = [f.name for f in route.dependant.body_params if f.field_info.annotation is int]
            found += [(method, fill(good), {"model": "m", "seeds": "", **{f: 1 for f in form}, name: value},
                       f"{path} form {name}={value}") for name in form]
    return found


@pytest.mark.parametrize("role", ["admin", "agent"])
def test_every_integer_parameter_refuses_what_no_database_holds(client, keys, role):
    found = cases(client.app)
    assert len({what.split()[0] for *_, what in found}) >= 15, "routes with integer parameters went missing"
    for method, url, form, what in found:
        response = client.request(method, url, headers={**auth(keys[role]), "Origin": "http://testserver"},
                                  data=form, follow_redirects=False)
        allowed = (404, 422) if role == "admin" else (403, 404, 422)  # an agent on an admin route: 403 first
        assert response.status_code in allowed, (what, response.status_code, response.text[:300])
        assert response.headers["content-type"].startswith("application/json"), what
        assert response.json()["detail"], what


def test_an_unexpected_error_is_a_json_500_without_a_traceback(settings, sessions, keys):
    app = create_app(settings, sessions)

    @app.get("/api/v1/boom")
    def boom():
        raise RuntimeError("secret internals /etc/encore")

    with TestClient(app, raise_server_exceptions=False) as client:
        response = client.get("/api/v1/boom")
    assert response.status_code == 500 and response.json() == {"detail": "internal error"}
    assert "secret" not in response.text and "Traceback" not in response.text


def test_a_number_out_of_the_databases_range_that_slips_past_a_route_is_still_a_422(settings, sessions):
    app = create_app(settings, sessions)

    @app.get("/api/v1/unbounded/{n}")
    def unbounded(n: int, session: SessionDep):  # no bound, on purpose
        return {"found": session.get(Run, n) is not None}

    with TestClient(app, raise_server_exceptions=False) as client:
        assert client.get("/api/v1/unbounded/1").json() == {"found": False}
        for value in (2**63, 2**70, -(2**63) - 1):
            response = client.get(f"/api/v1/unbounded/{value}")
            assert response.status_code == 422 and "out of range" in response.json()["detail"], response.text
