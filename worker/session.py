"""The trusted side of the API for one episode: validates each request, draws on its budget, serves
it from the backend and records it in the trace."""

from __future__ import annotations

import time
from collections import Counter

import numpy as np

from sandbox.api_spec import CALLS, ArgumentError, validate
from worker.backends.base import Backend, EpisodeEnded
from worker.perception import Perception, deproject

DEFAULT_BUDGETS = {"capture": 60, "motion": 400, "perception": 60, "sense": 10_000, "log": 1_000}
TRACE_ARRAY_ITEMS = 16


PRIVATE_FRAME_KEYS = ("segmentation", "labels")  # the oracle's ground truth stays in the worker


class ApiSession:
    def __init__(self, backend: Backend, budgets: dict, perception: Perception):
        self.backend = backend
        self.perception = perception
        self.limits = {family: int(budgets.get(family, DEFAULT_BUDGETS[family])) for family in DEFAULT_BUDGETS}
        self.by_call: Counter[str] = Counter()
        self.by_family: Counter[str] = Counter()
        self.trace: list[dict] = []
        self.logs: list[str] = []
        self.frames: dict[str, dict] = {}  # the latest capture of each camera
        self.last_camera: str | None = None
        self.on_capture = None  # called with (trace index, frame) for each capture (the episode's media)
        self.setup_seconds = 0.0  # building the world, starting the program
        self.rendering_seconds = 0.0  # inside capture()
        self.program_seconds = 0.0  # waiting for the program's next request

    def serve(self, name: object, args: object) -> dict:
        """The reply for one request; raises EpisodeEnded when the episode is over."""
        try:
            call, kwargs = validate(name, args)
        except ArgumentError as exc:
            self._record(str(name)[:64], args, error=str(exc))
            return {"error": str(exc)}
        if self.by_family[call.family] >= self.limits[call.family]:
            self._record(call.name, kwargs, error=f"{call.family} budget of {self.limits[call.family]} spent")
            raise EpisodeEnded(f"budget:{call.family}")
        self.by_call[call.name] += 1
        self.by_family[call.family] += 1
        started = time.perf_counter()
        try:
            value = self._dispatch(call.name, kwargs)
        except EpisodeEnded as ended:
            self._record(call.name, kwargs, ended=ended.reason, started=started)
            raise
        except ValueError as exc:  # the backend refused the arguments (unknown camera, wrist fixed...)
            self._record(call.name, kwargs, error=str(exc), started=started)
            return {"error": str(exc)}
        self._record(call.name, kwargs, result=value, started=started)
        return {"ok": value}

    def _dispatch(self, name: str, kwargs: dict):
        if name == "log":
            self.logs.append(kwargs["message"])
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
        return {"by_call": dict(self.by_call), "by_family": dict(self.by_family), "limits": self.limits}

    def _record(self, name, args, *, result=None, error=None, ended=None, started=None) -> None:
        entry = {"i": len(self.trace), "call": name, "args": summarize(args)}
        if error is not None:
            entry["error"] = error
        elif ended is not None:
            entry["ended"] = ended
        else:
            entry["result"] = summarize(result)
        entry["t_sim"] = round(self.backend.sim_time, 4)
        entry["step"] = self.backend.steps
        if started is not None:
            entry["ms"] = round((time.perf_counter() - started) * 1000, 3)
        self.trace.append(entry)


def summarize(value):
    """A short, JSON-safe account of a value for the trace: small arrays in full, big ones by shape."""
    if isinstance(value, np.ndarray):
        if value.dtype == bool:
            return {"mask": list(value.shape), "pixels": int(value.sum())}
        if value.size <= TRACE_ARRAY_ITEMS:
            return summarize(value.tolist())
        return {"array": list(value.shape), "dtype": str(value.dtype)}
    if isinstance(value, dict):
        return {str(k): summarize(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [summarize(v) for v in value[:TRACE_ARRAY_ITEMS]]
    if isinstance(value, (float, np.floating)):
        return round(float(value), 5)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, str):
        return value[:500]
    return value


assert set(DEFAULT_BUDGETS) >= {c.family for c in CALLS.values()}
