"""The one HTTP client of Encore's API. The CLI, the agent tools and the MCP server all talk to a server
through it: the key as a bearer token, every failure one readable `ApiFailure` (the status and the
server's own message), and the same way of waiting for a job (an upload, an analysis run) that the
server queued for its workers."""

from __future__ import annotations

import time
from collections.abc import Callable

import httpx

JOB_FINISHED = ("done", "failed")


class ApiFailure(Exception):
    """A request that failed: unreachable server (status None) or an HTTP error status with its detail."""

    def __init__(self, message: str, status: int | None = None, body=None):
        super().__init__(message)
        self.message, self.status, self.body = message, status, body


class ApiClient:
    def __init__(self, url: str, key: str | None, timeout: float = 30.0, http: httpx.Client | None = None):
        """`http`: an httpx client already pointed at {url}/api/v1 with the key (tests pass the app's
        TestClient); by default one is made."""
        headers = {"Authorization": f"Bearer {key}"} if key else {}
        self.url = url.rstrip("/")
        self._http = http or httpx.Client(base_url=f"{self.url}/api/v1", headers=headers, timeout=timeout)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> ApiClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def send(self, method: str, path: str, *, accept: tuple[int, ...] = (), **kwargs) -> httpx.Response:
        """The response; ApiFailure for a status >= 400 unless it is one of `accept`."""
        try:
            response = self._http.request(method, path, **kwargs)
        except httpx.HTTPError as exc:
            raise ApiFailure(f"cannot reach the Encore server at {self.url}: {exc}") from None
        if response.status_code >= 400 and response.status_code not in accept:
            raise ApiFailure(f"{response.status_code}: {detail(response)}", response.status_code, _body(response))
        return response

    def request(self, method: str, path: str, **kwargs):
        return self.send(method, path, **kwargs).json()

    def get_bytes(self, path: str) -> bytes:
        return self.send("GET", path).content

    def get(self, path: str, **kwargs):
        return self.request("GET", path, **kwargs)

    def post(self, path: str, **kwargs):
        return self.request("POST", path, **kwargs)

    def patch(self, path: str, **kwargs):
        return self.request("PATCH", path, **kwargs)

    def wait_for_job(self, job: dict, *, poll: float = 0.5, timeout: float | None = None,
                     progress: Callable[[dict], None] | None = None) -> dict:
        """Poll GET /jobs/{id} until the job is done. ApiFailure if it failed (with its reason) or is still
        unfinished after `timeout` seconds."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if progress is not None:
                progress(job)
            if job["state"] == "failed":
                raise ApiFailure(f"{job['kind']} job {job['id']} failed: {job['error']}", body=job)
            if job["state"] in JOB_FINISHED:
                return job
            if deadline is not None and time.monotonic() > deadline:
                raise ApiFailure(f"job {job['id']} is still {job['state']} after {timeout:.0f} s", body=job)
            time.sleep(poll)
            job = self.get(f"/jobs/{job['id']}")


def _body(response: httpx.Response):
    try:
        return response.json()
    except ValueError:
        return response.text


def detail(response: httpx.Response) -> str:
    """The server's message in one line (FastAPI's validation errors joined)."""
    body = _body(response)
    if isinstance(body, str):
        return body[:500]
    found = body.get("detail", body) if isinstance(body, dict) else body
    if isinstance(found, list):
        return "; ".join(f"{'.'.join(map(str, d.get('loc', [])))}: {d.get('msg')}" for d in found)
    return str(found)
