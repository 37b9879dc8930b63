"""The trusted side of the API for one episode: validates each request, draws on its budget, serves
it from the backend and records it in the trace.

Everything here is reached by what the program sends: a request is counted on its family's budget
before it is checked, a refused request also on the `refused` budget, and the trace keeps a bounded,
JSON-safe summary of each request (the stored trace has a byte cap; what is cut is said).
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter

import numpy as np

from sandbox.api_spec import CALLS, ArgumentError, validate
from worker.backends.base import Backend, EpisodeEnded
from worker.perception import Perception, deproject

DEFAULT_BUDGETS = {"capture": 60, "motion": 400, "perception": 60, "sense": 10_000, "log": 1_000, "refused": 100}
TRACE_ARRAY_ITEMS = 16
TRACE_STRING_CHARS = 500
TRACE_DEPTH = 5
TRACE_ENTRY_BYTES = 32 << 10  # one request's entry; past it, its arguments are only sized
TRACE_BYTES = 1 << 20  # the stored trace of one episode

PRIVATE_FRAME_KEYS = ("segmentation", "labels")  # the oracle's ground truth stays in the worker


class ApiSession:
    def __init__(self, backend: Backend, budgets: dict, perception: Perception):
        self.backend = backend
        self.perception = perception
        self.limits = {family: int(budgets.get(family, DEFAULT_BUDGETS[family])) for family in DEFAULT_BUDGETS}
        self.by_call: Counter[str] = Counter()
        self.by_family: Counter[str] = Counter()
        self.trace: list[dict] = []
        self.trace_bytes = 0
        self.trace_dropped = 0  # entries not stored once the trace reached TRACE_BYTES
        self.frames: dict[str, dict] = {}  # the latest capture of each camera
        self.last_camera: str | None = None
        self.on_capture = None  # called with (trace index, frame) for each capture (the episode's media)
        self.setup_seconds = 0.0  # building the world, starting the program
        self.rendering_seconds = 0.0  # inside capture()
        self.program_seconds = 0.0  # waiting for the program's next request

    def serve(self, name: object, args: object) -> dict:
        """The reply for one request; raises EpisodeEnded when the episode is over."""
        call = CALLS.get(name) if isinstance(name, str) else None
        if call is not None:
            self._draw(call.family, call.name, args)
            self.by_call[call.name] += 1
        try:
            call, kwargs = validate(name, args)
        except ArgumentError as exc:
            return self._refuse(name, args, str(exc))
        started = time.perf_counter()
        try:
            value = self._dispatch(call.name, kwargs)
        except EpisodeEnded as ended:
            self._record(call.name, kwargs, ended=ended.reason, started=started)
            raise
        except ValueError as exc:  # the backend refused the arguments (unknown camera, wrist fixed...)
            return self._refuse(call.name, kwargs, str(exc), started)
        self._record(call.name, kwargs, result=value, started=started)
        return {"ok": value}

    def _draw(self, family: str, name: object, args: object) -> None:
        """Count one request on `family`; past its limit the episode ends."""
        if self.by_family[family] >= self.limits[family]:
            self._record(name, args, error=f"{family} budget of {self.limits[family]} spent")
            raise EpisodeEnded(f"budget:{family}")
        self.by_family[family] += 1

    def _refuse(self, name: object, args: object, error: str, started: float | None = None) -> dict:
        self._draw("refused", name, args)
        self._record(name, args, error=error, started=started)
        return {"error": error}

    def _dispatch(self, name: str, kwargs: dict):
        if name == "log":
            return None
        if name == "capture":
            started = time.perf_counter()
            frame = {**self.backend.capture(kwargs["cam"]), "time": round(self.backend.sim_time, 6)}
            self.rendering_seconds += time.perf_counter() - started
            self.frames[frame["cam"]], self.last_camera = frame, frame["cam"]
            if self.on_capture is not None:
                self.on_capture(len(self.trace), frame)
            return {k: v for k, v in frame.items() if k not in PRIVATE_FRAME_KEYS}
        if name == "deproject":
            return deproject(self._frame(kwargs["cam"]), kwargs["u"], kwargs["v"])
        if name == "sam3":
            return self.perception.masks(self._frame(kwargs["cam"]), kwargs["q"])
        if name == "ground":
            return self.perception.boxes(self._frame(kwargs["cam"]), kwargs["q"])
        if name == "vqa":
            return self.perception.answer(self._frame(kwargs["cam"]), kwargs["q"])
        return getattr(self.backend, name)(**kwargs)

    def _frame(self, cam: str | None) -> dict:
        cam = cam or self.last_camera
        if cam not in self.frames:
            raise ValueError(f"no capture of camera {cam!r} yet: call api.capture() first" if cam
                             else "no capture yet: call api.capture(cam) first")
        return self.frames[cam]

    def counts(self) -> dict:
        counts = {"by_call": dict(self.by_call), "by_family": dict(self.by_family), "limits": self.limits}
        if self.trace_dropped:
            counts["trace_truncated"] = {"stored_bytes": self.trace_bytes, "dropped_entries": self.trace_dropped}
        return counts

    def _record(self, name, args, *, result=None, error=None, ended=None, started=None) -> None:
        logged = name == "log" and isinstance(args, dict)  # a validated log line is kept whole (<= 4096 chars)
        entry = {"i": len(self.trace), "call": summarize(name if isinstance(name, str) else repr(type(name)))[:64],
                 "args": dict(args) if logged else summarize(args)}
        if error is not None:
            entry["error"] = error[:TRACE_STRING_CHARS]
        elif ended is not None:
            entry["ended"] = ended
        else:
            entry["result"] = summarize(result)
        entry["t_sim"] = round(self.backend.sim_time, 4)
        entry["step"] = self.backend.steps
        if started is not None:
            entry["ms"] = round((time.perf_counter() - started) * 1000, 3)
        size = len(json.dumps(entry))
        if size > TRACE_ENTRY_BYTES:
            entry["args"] = {"omitted": f"{size} bytes of arguments"}
            entry.pop("result", None)
            size = len(json.dumps(entry))
        if self.trace_dropped or self.trace_bytes + size > TRACE_BYTES:
            self.trace_dropped += 1  # once cut, the trace stays cut: its indices keep meaning what they did
            return
        self.trace_bytes += size
        self.trace.append(entry)


def _number(number: float):
    if not math.isfinite(number):
        return str(number)
    if -1e15 < number < 1e15:  # five decimals by rounding the scaled number to an integer, as numpy
        return round(number * 100_000) / 100_000  # rounds: round(number, 5)'s figures in half its time
    return round(number, 5)


def summarize(value, depth: int = 0):
    """A short, JSON-safe account of any value for the trace: small arrays in full, big ones by shape,
    long strings and lists cut, nesting bounded, unknown types by name. It cannot raise."""
    if isinstance(value, float):  # first: a trace is mostly numbers (np.float64 is a float too)
        return _number(float(value))
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, (int, np.integer)):
        return int(value) if abs(int(value)) < 1 << 53 else str(int(value))
    if isinstance(value, np.floating):
        return summarize(float(value))
    if isinstance(value, np.ndarray):
        kind = value.dtype.kind  # a character: quicker to compare than the dtype itself
        if kind == "b":
            return {"mask": list(value.shape), "pixels": int(value.sum())}
        if value.size <= TRACE_ARRAY_ITEMS and kind in "iuf":
            if kind == "f" and value.ndim == 1 and depth < TRACE_DEPTH:  # a point, quicker than by its
                return [_number(x) for x in value.tolist()]  # list's path, to the same account
            return summarize(value.tolist(), depth)
        return {"array": list(value.shape), "dtype": str(value.dtype)}
    if isinstance(value, str):
        return value[:TRACE_STRING_CHARS]
    if isinstance(value, bytes):
        return {"bytes": len(value)}
    if depth >= TRACE_DEPTH:
        return "..."
    if isinstance(value, dict):
        return {str(k)[:64]: summarize(v, depth + 1) for k, v in list(value.items())[:TRACE_ARRAY_ITEMS]}
    if isinstance(value, (list, tuple)):
        return [summarize(v, depth + 1) for v in value[:TRACE_ARRAY_ITEMS]]
    return f"<{type(value).__name__}>"


assert set(DEFAULT_BUDGETS) >= {c.family for c in CALLS.values()}
