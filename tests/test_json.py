"""calib.json_types.to_json_types: numpy values, paths, tuples, NaN; json's own rules."""

from __future__ import annotations

import json
import math
from pathlib import Path, PurePosixPath

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calib.json_types import to_json_types

plain = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(),
    lambda inner: st.lists(inner, max_size=4)
    | st.dictionaries(st.text(max_size=5), inner, max_size=4),
    max_leaves=20,
)


def _same(a: object, b: object) -> bool:
    """Equality that counts NaN equal to NaN."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return type(a) is type(b) and a == b


def test_numpy_scalars_become_python_scalars() -> None:
    out = to_json_types({"f": np.float32(0.5), "i": np.int64(3), "b": np.bool_(True),
                         "u": np.uint8(7)})
    assert out == {"f": 0.5, "i": 3, "b": True, "u": 7}
    assert [type(v) for v in out.values()] == [float, int, bool, int]


def test_arrays_tuples_and_paths() -> None:
    out = to_json_types({"a": np.arange(6).reshape(2, 3), "t": (1, (2.0, "x")),
                         "p": Path("/tmp/run"), "q": PurePosixPath("a/b")})
    assert out == {"a": [[0, 1, 2], [3, 4, 5]], "t": [1, [2.0, "x"]], "p": "/tmp/run",
                   "q": "a/b"}
    assert type(out["a"][0][0]) is int


@pytest.mark.parametrize("x", [math.nan, math.inf, -math.inf, np.float64("nan"),
                               np.float32("inf")])
def test_nonfinite_kept_or_null(x: float) -> None:
    kept = to_json_types([x, np.array([x, 1.0])])
    assert math.isnan(kept[0]) if math.isnan(x) else kept[0] == float(x)
    assert type(kept[0]) is float and kept[1][1] == 1.0
    assert to_json_types([x, np.array([x, 1.0])], nonfinite="null") == [None, [None, 1.0]]
    # "null" output is strict JSON.
    json.dumps(to_json_types({"v": x}, nonfinite="null"), allow_nan=False)


def test_keys_as_json_writes_them() -> None:
    src = {3: "a", 2.5: "b", True: "c", None: "d", np.int64(4): "e", "s": "f"}
    out = to_json_types(src)
    assert out == {"3": "a", "2.5": "b", "true": "c", "null": "d", "4": "e", "s": "f"}
    assert out == json.loads(json.dumps({3: "a", 2.5: "b", True: "c", None: "d", 4: "e",
                                         "s": "f"}))


def test_unknown_values_raise_or_repr() -> None:
    with pytest.raises(TypeError, match="set"):
        to_json_types({"x": {1, 2}})
    assert to_json_types({"x": {1}, "y": b"ab"}, unknown="repr") == {"x": "{1}", "y": "b'ab'"}
    with pytest.raises(ValueError, match="nonfinite"):
        to_json_types(1.0, nonfinite="drop")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown"):
        to_json_types(1.0, unknown="skip")  # type: ignore[arg-type]


def test_input_not_modified() -> None:
    src = {"a": [1, (2, 3)], "b": {"c": np.zeros(2)}}
    out = to_json_types(src)
    out["a"].append(9)
    out["b"]["c"][0] = 5.0
    assert src["a"] == [1, (2, 3)] and np.all(src["b"]["c"] == 0.0)


@given(plain)
def test_plain_values_unchanged_and_match_a_json_round_trip(obj: object) -> None:
    out = to_json_types(obj)
    assert _same(out, obj)
    assert _same(out, json.loads(json.dumps(obj)))
    strict = to_json_types(obj, nonfinite="null")
    json.dumps(strict, allow_nan=False)
