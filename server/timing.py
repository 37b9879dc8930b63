"""`Server-Timing: app;dur=<ms>` on every response: the time from the request reaching the application to
its response starting, waits for a thread or a database slot included. A client then tells the server's
own time from what its network, its scheduler or its own process added (bench/load.py reports both)."""

from __future__ import annotations

import time


class ServerTiming:
    """A pure ASGI middleware (no response buffering, so event streams pass through as they are)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        started = time.perf_counter()

        async def timed_send(message):
            if message["type"] == "http.response.start":
                elapsed = (time.perf_counter() - started) * 1000
                message = {**message, "headers": [*message.get("headers", []),
                                                  (b"server-timing", f"app;dur={elapsed:.1f}".encode())]}
            await send(message)

        await self.app(scope, receive, timed_send)
