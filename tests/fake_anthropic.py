"""A local stand-in for the Anthropic Messages API (POST /v1/messages) that plays a scripted agent.

The script is a list of functions; each takes the request body and returns the assistant's content
blocks. Every request is recorded. `overload_first` answers the first request with a 529, which the
SDK must retry.
"""

from __future__ import annotations

import json
import threading
import time

import uvicorn
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from tests.live import free_port

INPUT_TOKENS, OUTPUT_TOKENS = 1000, 50


class FakeMessagesAPI:
    def __init__(self, script: list, overload_first: bool = True):
        self.script, self.overload_first = script, overload_first
        self.requests: list[dict] = []
        self.headers: list[dict] = []
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        app = FastAPI()
        app.post("/v1/messages")(self._messages)
        self._server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning"))
        self._thread = threading.Thread(target=self._server.run, daemon=True)

    def __enter__(self):
        self._thread.start()
        while not self._server.started:
            time.sleep(0.05)
        return self

    def __exit__(self, *exc):
        self._server.should_exit = True
        self._thread.join(10)

    async def _messages(self, request: Request):
        body = await request.json()
        self.headers.append(dict(request.headers))
        if self.overload_first and not self.requests:
            self.requests.append({"overloaded": True})
            return JSONResponse({"type": "error", "error": {"type": "overloaded_error", "message": "Overloaded"}},
                                status_code=529)
        self.requests.append(body)
        turn = sum(1 for m in body["messages"] if m["role"] == "assistant")
        content = self.script[turn](body) if turn < len(self.script) else [{"type": "text", "text": "Done."}]
        uses_tools = any(block["type"] == "tool_use" for block in content)
        return {"id": f"msg_{turn}", "type": "message", "role": "assistant", "model": body["model"],
                "content": content, "stop_reason": "tool_use" if uses_tools else "end_turn", "stop_sequence": None,
                "usage": {"input_tokens": INPUT_TOKENS, "output_tokens": OUTPUT_TOKENS}}


def tool_use(name: str, arguments: dict, turn_id: str) -> list[dict]:
    return [{"type": "text", "text": f"Calling {name}."},
            {"type": "tool_use", "id": f"toolu_{turn_id}", "name": name, "input": arguments}]


def last_result(body: dict) -> str:
    """The text of the last tool result the agent received."""
    for block in reversed(body["messages"][-1]["content"]):
        if block.get("type") == "tool_result":
            return "".join(part.get("text", "") for part in block["content"] if part["type"] == "text")
    raise AssertionError("no tool result in the last message")


def last_version(body: dict) -> int:
    return json.loads(last_result(body))["version"]
