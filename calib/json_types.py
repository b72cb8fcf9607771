"""One JSON cleaner: numpy values, paths and tuples to the plain types :mod:`json` writes.

API
---
``to_json_types(obj, *, nonfinite="keep", unknown="error") -> Any``

Returns a new value built only of ``dict`` (``str`` keys), ``list``, ``str``, ``int``, ``float``,
``bool`` and ``None``, recursively:

- a mapping becomes a ``dict``; its keys become strings the way :func:`json.dumps` writes them
  (``1 -> "1"``, ``True -> "true"``, ``None -> "null"``; other keys ``str(key)``);
- a ``list`` or ``tuple`` becomes a ``list``, a numpy array its nested ``tolist()``;
- a numpy scalar becomes the Python scalar it holds (``np.float64(2) -> 2.0``,
  ``np.int64(3) -> 3``, ``np.bool_(True) -> True``);
- a :class:`pathlib.PurePath` becomes its string;
- a float NaN or infinity is kept (``nonfinite="keep"``, what ``json.dumps`` writes as ``NaN``
  and YAML as ``.nan``) or becomes ``None`` (``nonfinite="null"``, strict JSON);
- anything else raises :class:`TypeError` (``unknown="error"``) or becomes its ``repr``
  (``unknown="repr"``, for free-form metadata that must never stop a writer).

Used for the metadata a log writer persists (:func:`calib.io.records.persisted_meta`), the
calibration file's ``fit`` record (:mod:`calib.robot`) and the command line's ``--json`` output.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import PurePath
from typing import Any, Literal

import numpy as np

__all__ = ["to_json_types"]


def to_json_types(
    obj: Any,
    *,
    nonfinite: Literal["keep", "null"] = "keep",
    unknown: Literal["error", "repr"] = "error",
) -> Any:
    """``obj`` as plain JSON types (see the module notes for every rule).

    Parameters
    ----------
    obj : any
        Nested mappings, sequences, numpy arrays and scalars, paths, plain values.
    nonfinite : {"keep", "null"}
        Keep NaN and infinite floats, or turn them into ``None``.
    unknown : {"error", "repr"}
        For a value of any other type: raise, or use ``repr(value)``.

    Returns
    -------
    dict, list, str, int, float, bool or None
        A new value; ``obj`` is not modified.

    Raises
    ------
    TypeError
        For a value of another type when ``unknown="error"``.
    ValueError
        For an unknown ``nonfinite`` or ``unknown`` option.
    """
    if nonfinite not in ("keep", "null"):
        raise ValueError(f"nonfinite must be 'keep' or 'null', got {nonfinite!r}")
    if unknown not in ("error", "repr"):
        raise ValueError(f"unknown must be 'error' or 'repr', got {unknown!r}")
    return _clean(obj, nonfinite == "null", unknown == "repr")


def _clean(obj: Any, null: bool, use_repr: bool) -> Any:
    if isinstance(obj, np.generic):
        obj = obj.item()
    if obj is None or isinstance(obj, (str, bool, int)):
        return obj
    if isinstance(obj, float):
        return None if null and not math.isfinite(obj) else obj
    if isinstance(obj, Mapping):
        return {_key(k): _clean(v, null, use_repr) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v, null, use_repr) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist(), null, use_repr)
    if isinstance(obj, PurePath):
        return str(obj)
    if use_repr:
        return repr(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _key(k: Any) -> str:
    """A mapping key as :func:`json.dumps` writes it."""
    if isinstance(k, np.generic):
        k = k.item()
    if isinstance(k, str):
        return k
    if k is None or isinstance(k, (bool, int, float)):
        return json.dumps(k)
    return str(k)
