"""The development loop (paper §3.3): one fresh agent on the Anthropic Messages API, with tool use,
developing one cell until it freezes a version or a limit stops it. The same brief for every cell.

The official SDK does the HTTP: the key comes from ANTHROPIC_API_KEY only (ANTHROPIC_BASE_URL may
point elsewhere), and it retries overloads and rate limits with backoff (`max_retries`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import anthropic

from server.agents.tools import TOOLS, CellTools, LimitReached, ToolError

SYSTEM = """\
You are a robotics engineer developing a policy program for one cell of an evaluation. You work only
through the tools you are given. Read the brief first. Study the demonstrations' packs with analysis
code you write (run_analysis), write a program against the API in the brief, submit it, run it on
development seeds (within the cell's budget, which the brief states), read what happened, and improve
it. Unless the brief says development feedback is on, you are not told whether an episode succeeded:
your program must check its own outcome from what it senses, and you must judge from the traces, the
frames it captured, the printed output and what your program logs. When you are confident in a version,
freeze it: that one version is evaluated on seeds you never see."""

DEFAULT_LIMITS = {"max_turns": 250, "max_output_tokens": 200_000, "max_wall_seconds": 4 * 3600,
                  "max_versions": 20, "max_dev_episodes": 150, "max_tokens_per_turn": 8192}
# USD per million tokens (input, output, cache read); set ENCORE_AGENT_PRICES to override.
PRICES = {"claude-opus": (15.0, 75.0, 1.5), "claude-sonnet": (3.0, 15.0, 0.3), "claude-haiku": (1.0, 5.0, 0.1)}


@dataclass
class Usage:
    turns: int = 0
    tool_calls: int = 0
    input_tokens: int = 0
    output_tokens: int = 0
    cache_read_tokens: int = 0

    def add(self, usage) -> None:
        self.turns += 1
        self.input_tokens += getattr(usage, "input_tokens", 0) or 0
        self.output_tokens += getattr(usage, "output_tokens", 0) or 0
        self.cache_read_tokens += getattr(usage, "cache_read_input_tokens", 0) or 0

    def cost(self, model: str, prices: dict = PRICES) -> float | None:
        rate = next((r for prefix, r in prices.items() if model.startswith(prefix)), None)
        if rate is None:
            return None
        return round((self.input_tokens * rate[0] + self.output_tokens * rate[1] + self.cache_read_tokens * rate[2])
                     / 1e6, 6)


@dataclass
class Outcome:
    stop_reason: str  # frozen | finished | limit:<name> | stopped | error
    usage: Usage
    transcript: list = field(default_factory=list)
    error: str | None = None


def _for_api(blocks: list[dict]) -> list[dict]:
    """Tool-result content in the Messages API's shape."""
    return [{"type": "image", "source": {"type": "base64", "media_type": b["media_type"], "data": b["data"]}}
            if b["type"] == "image" else b for b in blocks]


def _for_transcript(content) -> list:
    """What is stored: text and tool calls as they were, images as a note of their size."""
    stored = []
    for block in content if isinstance(content, list) else [{"type": "text", "text": content}]:
        block = block.model_dump() if hasattr(block, "model_dump") else dict(block)
        if block.get("type") == "tool_result":
            block["content"] = _for_transcript(block.get("content", []))
        elif block.get("type") == "image":
            data = block.get("data") or block.get("source", {}).get("data", "")
            block = {"type": "image", "bytes": len(data) * 3 // 4}
        stored.append(block)
    return stored


class DevelopmentLoop:
    def __init__(self, tools: CellTools, model: str, limits: dict | None = None, client: anthropic.Anthropic | None = None,
                 on_turn=None, should_stop=None):
        self.tools, self.model = tools, model
        self.limits = {**DEFAULT_LIMITS, **(limits or {})}
        self.client = client or anthropic.Anthropic(max_retries=8)
        self.on_turn = on_turn or (lambda outcome: None)
        self.should_stop = should_stop or (lambda: False)

    def run(self) -> Outcome:
        started = time.monotonic()
        usage, transcript = Usage(), []
        brief = self.tools.read_brief()[0]["text"]
        messages = [{"role": "user", "content": f"{brief}\n\nDevelop the policy program for this cell, then freeze it."}]
        transcript.append({"role": "user", "content": _for_transcript(messages[0]["content"])})
        try:
            while True:
                self._check_limits(usage, started)
                response = self.client.messages.create(
                    model=self.model, max_tokens=self.limits["max_tokens_per_turn"], system=SYSTEM, tools=TOOLS,
                    messages=messages)
                usage.add(response.usage)
                assistant = [block.model_dump(exclude_none=True) for block in response.content]
                messages.append({"role": "assistant", "content": assistant})
                transcript.append({"role": "assistant", "content": _for_transcript(assistant),
                                   "usage": response.usage.model_dump(exclude_none=True)})
                calls = [b for b in response.content if b.type == "tool_use"]
                if not calls:
                    self.on_turn(Outcome("running", usage, transcript))
                    return Outcome("frozen" if self.tools.frozen_version else "finished", usage, transcript)
                results = [self._call(call, usage) for call in calls]
                messages.append({"role": "user", "content": results})
                transcript.append({"role": "user", "content": _for_transcript(results)})
                self.on_turn(Outcome("running", usage, transcript))
                if self.tools.frozen_version is not None:
                    return Outcome("frozen", usage, transcript)
        except LimitReached as limit:
            return Outcome(limit.reason, usage, transcript)
        except anthropic.APIError as exc:
            return Outcome("error", usage, transcript, f"{type(exc).__name__}: {exc}")

    def _call(self, call, usage: Usage) -> dict:
        usage.tool_calls += 1
        try:
            content, is_error = _for_api(self.tools.call(call.name, call.input)), False
        except ToolError as exc:
            content, is_error = [{"type": "text", "text": str(exc)}], True
        return {"type": "tool_result", "tool_use_id": call.id, "content": content, "is_error": is_error}

    def _check_limits(self, usage: Usage, started: float) -> None:
        if self.should_stop():
            raise LimitReached("stopped")
        if usage.turns >= self.limits["max_turns"]:
            raise LimitReached("limit:turns")
        if usage.output_tokens >= self.limits["max_output_tokens"]:
            raise LimitReached("limit:output_tokens")
        if time.monotonic() - started >= self.limits["max_wall_seconds"]:
            raise LimitReached("limit:wall_time")
