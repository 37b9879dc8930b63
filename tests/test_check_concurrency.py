"""The static check under concurrent submissions: the server checks programs on many threads at once,
and CPython's AST constructor keeps its recursion depth in interpreter-wide state (see
sandbox/static_check.py), so a parse another thread interleaves with one in progress must not break it."""

from __future__ import annotations

import gc
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

from sandbox import static_check

NESTED = "def run(api):\n    x = " + "[" * 60 + "1" + "]" * 60 + "\n    return x\n"
LONG = "def run(api):\n" + "".join(f"    a{i} = api.eef()[{i % 3}] + {i} * (1 + 2)\n" for i in range(150))
DEEP_IFS = "def run(api):\n" + "".join("    " * (i + 1) + "if api:\n" for i in range(60)) + "    " * 61 + "pass\n"
TOO_DEEP = "def run(api):\n    x = 1" + " + 1" * 10000 + "\n"
REFUSED = "import os\n\ndef run(api):\n    api.env.reset()\n"
PROGRAMS = [NESTED, LONG, DEEP_IFS, TOO_DEEP, REFUSED]


def test_a_parse_interleaved_with_another_threads_parse_is_unharmed():
    """Deterministic: a collection during thread A's parse runs Python code (a gc callback) that lets
    thread B check a program meanwhile. Without the parse lock A's parse fails with SystemError; with
    it, B waits for A (the callback gives up waiting after a second) and both verdicts come back."""
    inside_parse = threading.Event()
    other_done = threading.Event()
    verdicts = {}

    def other():
        verdicts["B"] = static_check.check(LONG)
        other_done.set()

    def on_collection(phase, _info):
        frame = sys._getframe(1)
        if (phase == "start" and not inside_parse.is_set() and threading.current_thread().name == "A"
                and frame.f_code is static_check.ast.parse.__code__):
            inside_parse.set()
            threading.Thread(target=other, daemon=True).start()
            other_done.wait(1.0)

    def first():
        verdicts["A"] = static_check.check(NESTED)

    thresholds = gc.get_threshold()
    gc.callbacks.append(on_collection)
    gc.set_threshold(1)
    try:
        a = threading.Thread(target=first, name="A")
        a.start()
        a.join(10)
    finally:
        gc.set_threshold(*thresholds)
        gc.callbacks.remove(on_collection)
    assert other_done.wait(10)
    assert inside_parse.is_set(), "the collection never ran inside ast.parse: the test did not interleave"
    assert verdicts["A"].ok and verdicts["B"].ok, verdicts


def test_many_threads_check_many_programs_at_once():
    """What the server does under 50 agents, with garbage that has finalizers (as a server's has)
    collected during the parses: every verdict is the one a single thread gets."""
    expected = {source: static_check.check(source).as_dict() for source in PROGRAMS}
    assert not expected[TOO_DEEP]["ok"] and expected[TOO_DEEP]["violations"][0]["code"] == "nesting"

    class Finalized:
        def __init__(self):
            self.cycle = self

        def __del__(self):
            sum(range(50))  # Python code run by the collector: the GIL may change hands here

    def check(source: str) -> dict:
        for _ in range(3):
            Finalized()
        return static_check.check(source).as_dict()

    thresholds = gc.get_threshold()
    interval = sys.getswitchinterval()
    gc.set_threshold(25)
    sys.setswitchinterval(1e-5)
    try:
        with ThreadPoolExecutor(16) as pool:
            sources = PROGRAMS * 30
            verdicts = list(pool.map(check, sources))
    finally:
        gc.set_threshold(*thresholds)
        sys.setswitchinterval(interval)
    assert all(verdict == expected[source] for source, verdict in zip(sources, verdicts))


def test_nesting_too_deep_to_parse_is_a_violation_not_an_error():
    for source in (TOO_DEEP, "def run(api):\n    x = " + "-" * 30000 + "1\n"):
        verdict = static_check.check(source)
        assert [v.code for v in verdict.violations] == ["nesting"]
