"""The tools a development agent gets, all scoped to its one cell, over the HTTP API with the cell's
agent key: the key's scope is the boundary (no benchmark files, no other cell, no sealed results).

Results are uninterpreted: development episodes come back as what happened (exit, steps, calls,
errors, printed output, the trace), never as a success flag; the agent must verify outcomes itself.
Content is a list of blocks: {"type": "text", "text"} or {"type": "image", "media_type", "data"}.
"""

from __future__ import annotations

import base64
import io
import json
import time

import numpy as np

from server.client import ApiClient, ApiFailure
from server.errors import Invalid
from server.runs.service import count_seeds

MAX_TEXT = 30_000
LONG_LIST = 24
POLL_SECONDS = 0.5
RUN_TIMEOUT_SECONDS = 1800
ANALYSIS_TIMEOUT_SECONDS = 120  # the job's wait for a worker, and the run's own wall clock (60 s)

VERSION = {"type": "string", "description": "the version as submit_program named it, CELL@NUMBER"}
TOOLS = [
    {"name": "read_brief", "description": "The cell's brief: task, robot, API reference, budgets, packs, rules.",
     "input_schema": {"type": "object", "properties": {}}},
    {"name": "list_pack_files", "description": "Every file of every pack of this cell, with its size.",
     "input_schema": {"type": "object", "properties": {}}},
    {"name": "read_pack_file",
     "description": "One pack file: JSON as text (long arrays summarized), .npy as a summary, PNG as an image.",
     "input_schema": {"type": "object", "properties": {
         "pack": {"type": "integer", "description": "the pack's position (0, 1, ...)"},
         "path": {"type": "string", "description": "e.g. pack.json, events.json, keyframes/t0012_corner.png"}},
         "required": ["pack", "path"]}},
    {"name": "run_analysis",
     "description": "Run Python on the packs (the working directory holds pack_0/, pack_1/ ..., read-only; numpy, "
                    "scipy, cv2, matplotlib). Printed output comes back; so do images passed to show(array) and "
                    "matplotlib figures left open.",
     "input_schema": {"type": "object", "properties": {"code": {"type": "string"}}, "required": ["code"]}},
    {"name": "submit_program",
     "description": "Submit a version of the policy program (a module with run(api)); returns its name "
                    "(CELL@NUMBER, for run_development and freeze) and the static check's verdict.",
     "input_schema": {"type": "object", "properties": {"source": {"type": "string"}}, "required": ["source"]}},
    {"name": "run_development",
     "description": "Run a version on development seeds (e.g. '51-53') and wait; returns what happened in each "
                    "episode (how it ended, steps, calls, errors, printed output, the call trace; each capture "
                    "lists its frame for read_frame).",
     "input_schema": {"type": "object", "properties": {
         "version": VERSION, "seeds": {"type": "string"}}, "required": ["version", "seeds"]}},
    {"name": "read_frame",
     "description": "A frame your program captured in a development episode, as it got it (RGB), by the "
                    "'frame' hash that run_development lists for the capture.",
     "input_schema": {"type": "object", "properties": {
         "run": {"type": "integer"}, "seed": {"type": "integer"}, "frame": {"type": "string"}},
         "required": ["run", "seed", "frame"]}},
    {"name": "freeze", "description": "Freeze a version: the one the sealed evaluation will run. Final.",
     "input_schema": {"type": "object", "properties": {"version": VERSION}, "required": ["version"]}},
]
TOOL_NAMES = {tool["name"] for tool in TOOLS}

# How an episode ended, in words (the server shows an agent no ending derived from the success signal).
EXITS = {
    "returned": "run() returned", "raised": "run() raised", "horizon": "the step horizon was reached",
    "wall_clock": "the wall-clock limit was reached", "cpu_limit": "the CPU-time limit was reached",
    "crashed": "the program's process crashed", "jail_violation": "a forbidden system call killed the program",
    "protocol_error": "the program broke the channel's protocol", "refused": "the static check refused it",
    "infrastructure": "the worker failed (not the program)", "ended": "the episode ended",
}


class ToolError(Exception):
    """A tool call the agent got wrong (bad arguments, a refused request): told back to it as text."""


class LimitReached(Exception):
    """A session limit was reached; the session stops."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def text(value) -> dict:
    value = value if isinstance(value, str) else json.dumps(value, indent=1, default=str)
    return {"type": "text", "text": value[:MAX_TEXT] + ("\n[truncated]" if len(value) > MAX_TEXT else "")}


def image(data: bytes, media_type: str = "image/png") -> dict:
    return {"type": "image", "media_type": media_type, "data": base64.b64encode(data).decode()}


class CellTools:
    def __init__(self, url: str, key: str, cell: str, limits: dict | None = None, timeout: float = 120.0,
                 api: ApiClient | None = None):
        self.cell = cell
        self.api = api or ApiClient(url, key, timeout=timeout)
        self.limits = limits or {}
        self.versions_submitted = 0
        self.dev_episodes = 0
        self.frozen_version: int | None = None

    def close(self) -> None:
        self.api.close()

    def call(self, name: str, arguments: dict) -> list[dict]:
        if name not in TOOL_NAMES:
            raise ToolError(f"unknown tool {name!r}")
        try:
            return getattr(self, name)(**(arguments or {}))
        except TypeError as exc:
            raise ToolError(f"bad arguments for {name}: {exc}") from None

    def _request(self, method: str, path: str, **kwargs):
        """The response; a refusal is told back to the agent as the server's own words."""
        try:
            return self.api.send(method, path, **kwargs)
        except ApiFailure as exc:
            raise ToolError(exc.message[:4000]) from None

    # --- the tools ---------------------------------------------------------------------------------
    def read_brief(self) -> list[dict]:
        return [text(self._request("GET", f"/cells/{self.cell}/brief").json()["text"])]

    def list_pack_files(self) -> list[dict]:
        lines = []
        for pack in self._request("GET", f"/cells/{self.cell}/packs").json():
            manifest = self._request("GET", f"/cells/{self.cell}/packs/{pack['sha256']}/files/manifest.json").json()
            lines.append(f"pack {pack['position']} ({pack['variant']}, {pack['steps']} steps):")
            lines += [f"  {path}  {entry['bytes']} bytes" for path, entry in sorted(manifest["files"].items())]
        return [text("\n".join(lines) or "This cell has no packs.")]

    def read_pack_file(self, pack: int, path: str) -> list[dict]:
        packs = {p["position"]: p["sha256"] for p in self._request("GET", f"/cells/{self.cell}/packs").json()}
        if pack not in packs:
            raise ToolError(f"no pack {pack}; this cell has {sorted(packs) or 'none'}")
        data = self._request("GET", f"/cells/{self.cell}/packs/{packs[pack]}/files/{path}").content
        if path.endswith(".png"):
            return [image(data)]
        if path.endswith(".npy"):
            return [text(_summarize_array(np.load(io.BytesIO(data), allow_pickle=False)))]
        return [text(json.dumps(_summarize(json.loads(data)), indent=1))]

    def run_analysis(self, code: str) -> list[dict]:
        job = self._request("POST", f"/cells/{self.cell}/packs/analysis", json={"code": code}).json()
        try:  # a worker runs it: wait for the job, a bounded time
            job = self.api.wait_for_job(job, poll=POLL_SECONDS, timeout=ANALYSIS_TIMEOUT_SECONDS)
        except ApiFailure as exc:
            raise ToolError(f"the analysis could not be run: {exc.message}") from None
        result = job["result"]
        blocks = [text(f"exit: {result['exit_reason']}\n{result['output']}" + (f"\n{result['error']}" if result["error"]
                                                                              else ""))]
        return blocks + [image(base64.b64decode(i["png_base64"])) for i in result["images"]]

    def submit_program(self, source: str) -> list[dict]:
        self._check("max_versions", self.versions_submitted, 1, "program versions")
        response = self._request("POST", f"/cells/{self.cell}/versions", json={"source": source}, accept=(422,))
        if response.status_code == 422:
            refusal = response.json()
            if "violations" not in refusal:
                raise ToolError(str(refusal.get("detail", refusal))[:4000])
            return [text({"refused": refusal["detail"], "violations": refusal["violations"]})]
        version = response.json()
        self.versions_submitted += response.status_code == 201
        return [text({"version": version["ref"], "id": version["id"], "number": version["number"],
                      "sha256": version["sha256"], "check": version["check"], "new": response.status_code == 201})]

    def run_development(self, version: int | str, seeds: str) -> list[dict]:
        try:
            wanted = count_seeds(seeds)
        except Invalid as exc:
            raise ToolError(exc.message) from None
        self._check("max_dev_episodes", self.dev_episodes, wanted, "development episodes")
        run = self._request("POST", f"/versions/{version}/runs", json={"seeds": seeds}).json()
        self.dev_episodes += run["total"]
        deadline = time.monotonic() + RUN_TIMEOUT_SECONDS
        while run["state"] != "done" and time.monotonic() < deadline:
            time.sleep(POLL_SECONDS)
            run = self._request("GET", f"/runs/{run['id']}").json()
        episodes = [self._request("GET", f"/runs/{run['id']}/episodes/{seed}").json() for seed in run["seeds"]]
        return [text({"run": run["id"], "version": version, "episodes": [_uninterpreted(e) for e in episodes]})]

    def read_frame(self, run: int, seed: int, frame: str) -> list[dict]:
        data = self._request("GET", f"/runs/{int(run)}/episodes/{int(seed)}/frames/{frame}").content
        return [image(data, "image/jpeg")]

    def freeze(self, version: int | str) -> list[dict]:
        frozen = self._request("POST", f"/versions/{version}/freeze").json()
        self.frozen_version = frozen["id"]
        return [text({"frozen": frozen["ref"], "id": frozen["id"], "sha256": frozen["sha256"]})]

    def _check(self, limit: str, used: int, more: int, what: str) -> None:
        cap = self.limits.get(limit)
        if cap is not None and used + more > cap:
            raise ToolError(f"the session's limit of {cap} {what} would be exceeded ({used} used)")


def _uninterpreted(episode: dict) -> dict:
    """What happened, as the server shows it to this key: `success` only where development feedback is on."""
    trace = episode.get("trace") or []
    told = {
        "seed": episode["seed"], "ended": EXITS.get(episode["exit_reason"], episode["exit_reason"]),
        "steps": episode["steps"], "sim_time_s": episode["sim_time"], "calls": (episode.get("calls") or {}).get("by_call"),
        "error": episode.get("error"), "output": (episode.get("output") or "")[-4000:],
        "trace": [{k: v for k, v in t.items() if k in ("i", "call", "args", "result", "error", "ended", "t_sim", "frame")}
                  for t in trace[:200]],
    }
    if episode.get("success") is not None:
        told["success"] = episode["success"]
    return told


def _summarize(value):
    if isinstance(value, list) and len(value) > LONG_LIST and all(isinstance(v, (int, float)) for v in value):
        return {"numbers": len(value), "first": value[:8], "last": value[-4:], "min": min(value), "max": max(value)}
    if isinstance(value, list) and len(value) > LONG_LIST and all(isinstance(v, list) for v in value):
        return {"rows": len(value), "first": value[:6], "last": value[-3:]}
    if isinstance(value, list):
        return [_summarize(v) for v in value]
    if isinstance(value, dict):
        return {k: _summarize(v) for k, v in value.items()}
    return value


def _summarize_array(array: np.ndarray) -> str:
    lines = [f"array {array.shape} {array.dtype}"]
    if array.ndim == 2 and array.size:
        for column in range(array.shape[1]):
            c = array[:, column]
            lines.append(f"  column {column}: min {c.min():.4g} max {c.max():.4g} mean {c.mean():.4g}")
    with np.printoptions(precision=4, suppress=True, threshold=200):
        lines.append(f"first rows:\n{array[:8]}\nlast rows:\n{array[-4:]}")
    return "\n".join(lines)
