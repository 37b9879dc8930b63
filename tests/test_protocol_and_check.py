"""The channel's framing and the static check, on their own."""

import inspect
import os

import msgpack
import numpy as np
import pytest

from sandbox import protocol
from sandbox.api_spec import CALLS, REQUIRED, ArgumentError, validate
from sandbox.child import Api
from sandbox.static_check import check


@pytest.fixture
def pipe():
    r, w = os.pipe()
    yield r, w
    for fd in (r, w):
        try:
            os.close(fd)
        except OSError:
            pass


def test_round_trip_with_arrays(pipe):
    r, w = pipe
    frame = {"rgb": np.arange(12, dtype=np.uint8).reshape(2, 2, 3), "depth": np.ones((2, 2), np.float32), "t": 1.5}
    protocol.send(w, {"ok": frame})
    got = protocol.recv(r, max_bytes=1 << 20, arrays=True)["ok"]
    assert np.array_equal(got["rgb"], frame["rgb"]) and got["depth"].dtype == np.float32 and got["t"] == 1.5


def test_the_child_cannot_send_extension_types(pipe):
    r, w = pipe
    protocol.send(w, {"op": "call", "args": [np.zeros(3)]})
    with pytest.raises(protocol.ProtocolError) as err:
        protocol.recv(r, max_bytes=1 << 20, arrays=False)
    assert err.value.kind == "malformed"


@pytest.mark.parametrize("raw,kind", [
    (protocol.HEADER.pack(1 << 30), "oversize"),
    (protocol.HEADER.pack(3) + b"\xc1\xc1\xc1", "malformed"),
    (protocol.HEADER.pack(2) + msgpack.packb([1]), "malformed"),
    (protocol.HEADER.pack(100) + b"short", "closed"),
])
def test_bad_frames_are_classified(pipe, raw, kind):
    r, w = pipe
    os.write(w, raw)
    os.close(w)
    with pytest.raises(protocol.ProtocolError) as err:
        protocol.recv(r, max_bytes=1 << 20, arrays=False)
    assert err.value.kind == kind


def test_a_silent_peer_times_out(pipe):
    import time

    r, _w = pipe
    with pytest.raises(protocol.ProtocolError) as err:
        protocol.recv(r, max_bytes=1024, arrays=False, deadline=time.monotonic() + 0.05)
    assert err.value.kind == "timeout"


@pytest.mark.parametrize("name,args,message", [
    ("teleport", [], "unknown API call"),
    ("move", [], "missing its argument 'xyz'"),
    ("move", [[0, 0]], "expected 3 numbers"),
    ("move", [[0, 0, float("nan")]], "finite number"),
    ("move", [[0, 0, 0], [[1, 0, 0]]], "3x3"),
    ("grip", [True], "finite number"),
    ("capture", ["x" * 1000], "short string"),
    ("eef", [1, 2], "takes 1 arguments"),
    ("eef", [True], "arm index or name"),
    ("move_path", [[]], "1 to 100 points"),
    ("act", [[0] * 40], "at most 32"),
    ("eef", "nope", "must be a list"),
])
def test_requests_are_validated(name, args, message):
    with pytest.raises(ArgumentError, match=message):
        validate(name, args)


def test_valid_requests_fill_defaults():
    call, kwargs = validate("move", [[0.1, 0.2, 0.3]])
    assert call.family == "motion" and kwargs == {"xyz": [0.1, 0.2, 0.3], "R": None, "arm": None}


@pytest.mark.parametrize("source,ok", [
    ("def run(api):\n    pass\n", True),
    ("def run(api, verbose=False):\n    pass\n", True),
    ("def run(*args):\n    pass\n", True),
    ("def run(api, *, key):\n    pass\n", False),
    ("run = lambda api: None\n", False),
    ("class X:\n    def run(self, api): pass\n", False),
    ("def run(api):\n\tpass\n  pass\n", False),
    ("def run(api):\n    pass\n\x00", False),
])
def test_static_check(source, ok):
    assert check(source).ok is ok


def test_large_arrays_travel_through_the_sealed_frame_memory(pipe):
    from sandbox.frames import FrameReader, FrameWriter

    r, w = pipe
    writer = FrameWriter(capacity=4 << 20)
    reader = FrameReader(writer.fd)
    rgb = np.random.default_rng(0).integers(0, 255, (256, 256, 3), dtype=np.uint8)
    depth = np.random.default_rng(1).random((256, 256), dtype=np.float32)
    protocol.send(w, {"ok": {"rgb": rgb, "depth": depth, "K": np.eye(3)}}, frames=writer)
    raw = os.read(r, 1 << 20)
    assert len(raw) < 2048  # the pixels did not go through the pipe
    got = protocol.unpack(raw[4:], arrays=True, frames=reader)["ok"]
    assert np.array_equal(got["rgb"], rgb) and np.array_equal(got["depth"], depth) and np.array_equal(got["K"], np.eye(3))
    import mmap

    with pytest.raises(PermissionError):
        mmap.mmap(writer.fd, 4096, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
    with pytest.raises(PermissionError):
        os.write(writer.fd, b"x")
    writer.close()


ALLOWED_CONSTRUCTS = """
import numpy as np
from numpy.linalg import norm
from scipy.spatial.transform import Rotation
from dataclasses import dataclass
import threading

PROVENANCE = {"LIFT_M": "measured in development", "GRIP": {"source": "pack", "allowed": True}}
LIFT_M = 0.1


@dataclass
class Target:
    xyz: list
    count: int = 0


class Grasp(Target):
    def __init__(self, xyz):
        super().__init__(xyz)
        self._tries = 0

    def __repr__(self):
        return f"Grasp({self.xyz!r}, {type(self).__name__})"


def _helper(table: dict, key: str) -> float:
    table[key] += 1
    grasp = Grasp([0, 0, 0])
    grasp.count += 2
    height: float = 3.0
    label = "{} of {}".format(1, 2)
    match key:
        case "a":
            pass
        case _:
            pass
    total = sum(range(10 ** 6))
    done = total > 0  # a local called `done` is the program's own business
    return getattr(grasp, "count", 0) + height


def run(api):
    api.eef()
    if __name__ == "__main__":
        pass
"""


def test_what_llm_written_code_does_passes():
    verdict = check(ALLOWED_CONSTRUCTS)
    assert verdict.ok, [str(v) for v in verdict.violations]
    assert verdict.provenance == {"LIFT_M": "measured in development", "GRIP": {"source": "pack", "allowed": True}}


@pytest.mark.parametrize("line,code", [
    ("import os", "import"),
    ("import subprocess", "import"),
    ("from ctypes import CDLL", "import"),
    ("from . import sibling", "import"),
    ("from numpy import *", "import"),
    ("x = ().__class__.__bases__", "dunder"),
    ("x = api.__dict__", "dunder"),
    ("x = __builtins__", "dunder"),
    ("__import__('os')", "dunder"),
    ("eval('1')", "dynamic-code"),
    ("exec('x = 1')", "dynamic-code"),
    ("compile('1', 'f', 'eval')", "dynamic-code"),
    ("open('/etc/passwd')", "dynamic-code"),
    ("getattr(api, name)", "dynamic-attribute"),
    ("getattr(api, '__class__')", "dunder"),
    ("if api.done: pass", "success-flag"),
    ("ok = info.success", "success-flag"),
    ("ok = obs.is_success", "success-flag"),
    ("ok = getattr(api, 'terminated')", "success-flag"),
    ("api.env.sim.data", "simulator"),
    ("env = api", "simulator"),
])
def test_refusals_name_line_and_column(line, code):
    source = f"def run(api):\n    name = 'x'\n    {line}\n"
    verdict = check(source)
    assert not verdict.ok
    found = [v for v in verdict.violations if v.code == code]
    assert found, [str(v) for v in verdict.violations]
    assert found[0].line == 3 and found[0].column >= 5


def test_every_violation_is_listed():
    verdict = check("import os\nimport socket\n\ndef run(api):\n    return api.done\n")
    assert [(v.code, v.line) for v in verdict.violations] == [("import", 1), ("import", 2), ("success-flag", 5)]


def test_provenance_must_be_a_literal():
    verdict = check("PROVENANCE = dict(a=1)\n\ndef run(api):\n    pass\n")
    assert [v.code for v in verdict.violations] == ["provenance"]


def test_the_api_methods_take_the_call_tables_signatures():
    """Each `api` method has its call's own parameters and defaults (a program's `help(api.move)` says
    so), sends its arguments as plain data in the table's order, and a call the signature refuses raises
    TypeError in the program without a request."""
    class Recording:
        def __init__(self):
            self.sent = []

        def call(self, name, args):
            self.sent.append((name, args))

    channel = Recording()
    api = Api(channel)
    for call in CALLS.values():
        if call.name == "log":  # joins its parts into one line itself
            continue
        parameters = list(inspect.signature(getattr(api, call.name)).parameters.values())
        assert [(p.name, p.default) for p in parameters] == [
            (p.name, inspect.Parameter.empty if p.default is REQUIRED else p.default) for p in call.params]
        assert getattr(api, call.name).__doc__ == call.doc
    api.move(np.array([0.1, 0.2, 0.3]), arm=np.int64(1))
    api.move_path(pts=[(0.1, 0.2, 0.3), np.zeros(3)])
    api.eef()
    assert channel.sent == [("move", [[0.1, 0.2, 0.3], None, 1]),
                            ("move_path", [[[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]], None, None]), ("eef", [None])]
    assert type(channel.sent[0][1][2]) is int  # a numpy integer goes out as a plain one
    for bad in (lambda: api.move(), lambda: api.eef(0, 1), lambda: api.grip(w=0.0, width=1.0)):
        with pytest.raises(TypeError):
            bad()
    assert len(channel.sent) == 3
