"""The trace's account of values (worker/session.py summarize): JSON-safe whatever it is given, and an
array's account the same as that of its list (the fast path for points must not change what is stored)."""

import json

import numpy as np
import pytest

from worker.session import TRACE_ARRAY_ITEMS, TRACE_DEPTH, TRACE_STRING_CHARS, summarize

ARRAYS = [
    np.array([0.1234567, -0.0, 1e300, -1e-12]),
    np.array([np.nan, np.inf, -np.inf, 2.0]),
    np.float32([0.1, 2.5, 3e38]),
    np.arange(5),
    np.eye(3),
    np.zeros(TRACE_ARRAY_ITEMS),
]


def nested(value, depth: int):
    for _ in range(depth):
        value = [value]
    return value


@pytest.mark.parametrize("array", ARRAYS, ids=lambda a: f"{a.dtype}{list(a.shape)}")
@pytest.mark.parametrize("depth", [0, TRACE_DEPTH - 1, TRACE_DEPTH])
def test_an_array_is_summarized_as_its_list(array, depth):
    assert summarize(nested(array, depth)) == summarize(nested(array.tolist(), depth))
    json.dumps(summarize(nested(array, depth)), allow_nan=False)


def test_every_value_has_a_json_safe_account():
    values = {
        "floats": [np.float64("nan"), float("inf"), np.float32(0.1), 1.234567891],
        "ints": [np.int64(2 ** 60), 2 ** 70, True, None],
        "text": ["x" * (TRACE_STRING_CHARS + 10), b"\x00\xff"],
        "arrays": [np.ones((64, 64)), np.zeros(3, dtype=bool), np.bool_(True)],
        "objects": [object(), {1: "a"}, tuple(range(40))],
    }
    account = summarize(values)
    json.dumps(account, allow_nan=False)
    assert account["floats"] == ["nan", "inf", 0.1, 1.23457]
    assert account["ints"] == ["1152921504606846976", "1180591620717411303424", True, None]
    assert account["text"] == ["x" * TRACE_STRING_CHARS, {"bytes": 2}]
    assert account["arrays"][:2] == [{"array": [64, 64], "dtype": "float64"}, {"mask": [3], "pixels": 0}]
    assert account["objects"][1] == {"1": "a"} and len(account["objects"][2]) == TRACE_ARRAY_ITEMS
