"""A small HTTP client for the CLI: turns every failure into one readable line. Also how a client
waits for a job (an upload, an analysis run) that the server queued for its workers."""

from __future__ import annotations

import time
from collections.abc import Callable

import httpx

JOB_FINISHED = ("done", "failed")


class JobTimeout(Exception):
    pass


def wait_for_job(get: Callable[[str], dict], job: dict, *, poll: float = 0.5, timeout: float | None = None,
                 progress: Callable[[dict], None] | None = None) -> dict:
    """Poll GET /jobs/{id} (through `get`, a path -> JSON function) until the job is done or failed.
    Raises JobTimeout past `timeout` seconds."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        if progress is not None:
            progress(job)
        if job["state"] in JOB_FINISHED:
            return job
        if deadline is not None and time.monotonic() > deadline:
            raise JobTimeout(f"job {job['id']} is still {job['state']} after {timeout:.0f} s")
        time.sleep(poll)
        job = get(f"/jobs/{job['id']}")


class CliError(Exception):
    pass


class Client:
    def __init__(self, url: str, key: str | None, timeout: float = 30.0):
        headers = {"Authorization": f"Bearer {key}"} if key else {}
        self.url = url.rstrip("/")
        self._http = httpx.Client(base_url=f"{self.url}/api/v1", headers=headers, timeout=timeout)

    def _send(self, method: str, path: str, **kwargs) -> httpx.Response:
        try:
            response = self._http.request(method, path, **kwargs)
        except httpx.HTTPError as exc:
            raise CliError(f"cannot reach the Encore server at {self.url}: {exc}") from None
        if response.status_code >= 400:
            raise CliError(f"{response.status_code}: {_detail(response)}")
        return response

    def request(self, method: str, path: str, **kwargs):
        return self._send(method, path, **kwargs).json()

    def get_bytes(self, path: str) -> bytes:
        return self._send("GET", path).content

    def get(self, path: str, **kwargs):
        return self.request("GET", path, **kwargs)

    def post(self, path: str, **kwargs):
        return self.request("POST", path, **kwargs)

    def patch(self, path: str, **kwargs):
        return self.request("PATCH", path, **kwargs)

    def wait_for_job(self, job: dict, **kwargs) -> dict:
        """The finished job; CliError if it failed (its reason) or did not finish within `timeout`."""
        try:
            job = wait_for_job(self.get, job, **kwargs)
        except JobTimeout as exc:
            raise CliError(str(exc)) from None
        if job["state"] == "failed":
            raise CliError(f"{job['kind']} job {job['id']} failed: {job['error']}")
        return job


def _detail(response: httpx.Response) -> str:
    try:
        body = response.json()
    except ValueError:
        return response.text[:500]
    detail = body.get("detail", body) if isinstance(body, dict) else body
    if isinstance(detail, list):  # FastAPI's validation errors
        return "; ".join(f"{'.'.join(map(str, d.get('loc', [])))}: {d.get('msg')}" for d in detail)
    return str(detail)
