"""The program's process: forked from the zygote and jailed, it runs the policy's `run(api)`.

Every `api` method is a request over the channel; the worker owns the world and answers. The process
holds no simulator, no database handle and no benchmark path, only the two ends of the channel.
"""

from __future__ import annotations

import linecache
import os
import sys
import threading
import traceback
import types

import numpy as np

from sandbox import protocol
from sandbox.api_spec import CALLS, REQUIRED
from sandbox.frames import FrameReader

PROGRAM_FILENAME = "policy.py"
PROGRAM_MODULE = "policy"


class ApiError(Exception):
    """The worker refused or could not serve a call (bad arguments, an unknown camera...)."""


class Channel:
    def __init__(self, down_fd: int, up_fd: int, frames: FrameReader):
        self._down, self._up, self._frames = down_fd, up_fd, frames
        self._lock = threading.Lock()

    def call(self, name: str, args: list):
        with self._lock:
            protocol.send(self._up, {"op": "call", "name": name, "args": args})
            reply = protocol.recv(self._down, max_bytes=protocol.MAX_REPLY_BYTES, arrays=True, frames=self._frames)
        if "error" in reply:
            raise ApiError(reply["error"])
        return reply.get("ok")

    def exit(self, status: str, error: str | None) -> None:
        protocol.send(self._up, {"op": "exit", "status": status, "error": error})


def _plain(value):
    """Arguments go out as plain lists and floats; the worker accepts nothing else."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


class Api:
    """The perception-and-action API handed to `run(api)`."""

    def __init__(self, channel: Channel):
        self._channel = channel

    def log(self, *parts) -> None:
        """Record a line in the episode trace."""
        self._channel.call("log", [" ".join(str(p) for p in parts)])


def _api_method(call):
    """A method with the call's own signature, made from source: a call costs a plain function call, where
    binding a generic signature took 6 us of every request."""
    names = [p.name for p in call.params]
    source = (f"def {call.name}(self, {', '.join(names)}):\n"
              f"    return self._channel.call({call.name!r}, [{', '.join(f'_plain({n})' for n in names)}])\n")
    namespace = {"_plain": _plain}
    exec(compile(source, f"<api.{call.name}>", "exec"), namespace)
    method = namespace[call.name]
    defaults = [p.default for p in call.params]
    while defaults and defaults[0] is REQUIRED:
        defaults.pop(0)
    if REQUIRED in defaults:
        raise ValueError(f"{call.name}: a required parameter after an optional one")
    method.__defaults__ = tuple(defaults) or None
    method.__doc__, method.__qualname__ = call.doc, f"Api.{call.name}"
    return method


for _call in CALLS.values():
    if not hasattr(Api, _call.name):
        setattr(Api, _call.name, _api_method(_call))


def run_program(source: str, api: Api) -> tuple[str, str | None]:
    """Returns (status, traceback): status is returned | raised."""
    linecache.cache[PROGRAM_FILENAME] = (len(source), None, source.splitlines(True), PROGRAM_FILENAME)
    module = types.ModuleType(PROGRAM_MODULE)
    module.__file__ = PROGRAM_FILENAME
    sys.modules[PROGRAM_MODULE] = module  # dataclasses and pickling look classes up by module
    namespace = module.__dict__
    try:
        exec(compile(source, PROGRAM_FILENAME, "exec"), namespace)
        namespace["run"](api)
    except SystemExit:
        return "returned", None
    except BaseException as exc:  # the program's own failure, reported as its traceback
        return "raised", program_traceback(exc)
    return "returned", None


def program_traceback(exc: BaseException, filename: str = PROGRAM_FILENAME) -> str:
    """The traceback restricted to the frames of `filename`, the code we were given."""
    # Source lines are looked up for those frames only: other files cannot be opened in the jail.
    tb = traceback.TracebackException.from_exception(exc, lookup_lines=False)
    frames = [f for f in tb.stack if f.filename == filename]
    tb.stack = traceback.StackSummary.from_list(
        [(f.filename, f.lineno, f.name, linecache.getline(filename, f.lineno).strip()) for f in frames])
    return redact_paths("".join(tb.format()))


def redact_paths(text: str) -> str:
    """Messages of library errors name files (`cannot import name x from y (/path/...)`): where the
    interpreter and this project live is none of the program's business."""
    project = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for prefix in sorted({sys.prefix, sys.base_prefix, sys.exec_prefix, project}, key=len, reverse=True):
        text = text.replace(prefix, "<...>")
    return text


def main(down_fd: int, up_fd: int, frames_fd: int) -> None:
    """Runs in the jailed child, forked from the zygote."""
    protocol.send(up_fd, {"op": "hello"})  # the jail is up; the program's clock starts now
    start = protocol.recv(down_fd, max_bytes=protocol.MAX_REPLY_BYTES, arrays=False)
    channel = Channel(down_fd, up_fd, FrameReader(frames_fd))
    status, error = run_program(start["source"], Api(channel))
    sys.stdout.flush()
    sys.stderr.flush()
    channel.exit(status, error)
    os._exit(0)
