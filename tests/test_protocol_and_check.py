"""The channel's framing and the static check, on their own."""

import os

import msgpack
import numpy as np
import pytest

from sandbox import protocol
from sandbox.api_spec import ArgumentError, validate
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
    ("eef", [1], "takes 0 arguments"),
    ("eef", "nope", "must be a list"),
])
def test_requests_are_validated(name, args, message):
    with pytest.raises(ArgumentError, match=message):
        validate(name, args)


def test_valid_requests_fill_defaults():
    call, kwargs = validate("move", [[0.1, 0.2, 0.3]])
    assert call.family == "motion" and kwargs == {"xyz": [0.1, 0.2, 0.3], "R": None}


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
