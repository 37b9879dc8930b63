"""A small HTTP client for the CLI: turns every failure into one readable line."""

from __future__ import annotations

import httpx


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


def _detail(response: httpx.Response) -> str:
    try:
        body = response.json()
    except ValueError:
        return response.text[:500]
    detail = body.get("detail", body) if isinstance(body, dict) else body
    if isinstance(detail, list):  # FastAPI's validation errors
        return "; ".join(f"{'.'.join(map(str, d.get('loc', [])))}: {d.get('msg')}" for d in detail)
    return str(detail)
