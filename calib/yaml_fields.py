"""Hardened YAML reading and writing, and the checks of a YAML mapping's fields.

Every file omnical reads as YAML (robot and calibration files, validation scenarios) goes through
:func:`load_yaml`: safe YAML only, YAML 1.2 exponent floats, unique keys, a size limit before
and after its aliases are expanded. The field checks (:func:`check_fields`,
:func:`float_field`, ...) raise :class:`calib.errors.RobotFileError` with the file and the
field named, and quote file content at most :data:`MAX_QUOTE` characters long.
"""

from __future__ import annotations

import difflib
import functools
import math
import re
import reprlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from calib.errors import RobotFileError
from calib.files import atomic_write
from calib.json_types import to_json_types
from calib.types import Array, PathLike

if TYPE_CHECKING:
    import yaml

__all__ = [
    "MAX_QUOTE",
    "MAX_YAML_BYTES",
    "MAX_YAML_NODES",
    "bool_field",
    "check_fields",
    "clip",
    "float_field",
    "is_number",
    "load_yaml",
    "mapping_field",
    "name_field",
    "number_matrix",
    "plain_number",
    "quote",
    "write_yaml",
]

#: Largest robot or calibration file read (bytes) and largest document once YAML aliases are
#: expanded (nodes): a calibration has a few hundred nodes, an alias bomb billions.
MAX_YAML_BYTES = 16 * 2**20
MAX_YAML_NODES = 200_000
#: Longest quotation of file content in an error message (characters).
MAX_QUOTE = 60

# -------------------------------------------------------------------- reading
# PyYAML is imported where a file is read or written, not by importing this module (which
# ``omnical info`` does, through calib.robot, without reading any YAML file).
@functools.cache
def _loader() -> type[yaml.SafeLoader]:
    """PyYAML's SafeLoader with three changes for robot and calibration files.

    - Numbers with an exponent and no dot (``4e-2``, ``2.8e4``, ``1E5``) are floats, as in YAML
      1.2 (PyYAML follows YAML 1.1, which reads them as strings).
    - A key given twice in one mapping is an error (YAML says keys are unique; PyYAML keeps the
      last one silently).
    - A document larger than :data:`MAX_YAML_NODES` nodes once its aliases are expanded (an
      "alias bomb"), or one with a recursive alias, is refused before it is constructed.
    """
    import yaml

    class Loader(yaml.SafeLoader):
        def construct_document(self, node: yaml.Node) -> Any:
            _check_expanded_size(node)
            return super().construct_document(node)

        def construct_mapping(self, node: yaml.MappingNode,
                              deep: bool = False) -> dict[Any, Any]:
            if isinstance(node, yaml.MappingNode):
                seen: dict[tuple[str, str], Any] = {}
                for key, _value in node.value:
                    if isinstance(key, yaml.ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
                        ident = (key.tag, key.value)
                        if ident in seen:
                            raise yaml.constructor.ConstructorError(
                                None, None, f"duplicate key {quote(key.value)}", key.start_mark)
                        seen[ident] = key
            return super().construct_mapping(node, deep=deep)

    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$"),
        list("-+0123456789."),
    )
    return Loader


class _TooLarge(Exception):
    """A document beyond :data:`MAX_YAML_NODES` nodes, or with a recursive alias."""


def _check_expanded_size(root: yaml.Node) -> None:
    """Count the nodes of ``root`` with every alias expanded; stop at the limit."""
    size: dict[int, int] = {}
    active: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            active.discard(key)
            total = 1 + sum(size[id(c)] for c in _children(node))
            if total > MAX_YAML_NODES:
                raise _TooLarge(f"the document expands to more than {MAX_YAML_NODES} nodes "
                                "(YAML aliases); refusing to read it")
            size[key] = total
            continue
        if key in size:
            continue
        if key in active:
            raise _TooLarge("a YAML alias refers to a node that contains it (recursive data)")
        active.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in _children(node) if id(c) not in size)


def _children(node: yaml.Node) -> list[yaml.Node]:
    import yaml

    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def load_yaml(path: PathLike, what: str = "robot file") -> Any:
    """Parse a YAML file the way every robot and calibration file is read.

    Safe YAML only (no tags that build objects), YAML 1.2 exponent floats, unique keys, at most
    :data:`MAX_YAML_BYTES` bytes and :data:`MAX_YAML_NODES` nodes with aliases expanded; a UTF-8
    byte-order mark is skipped.

    Parameters
    ----------
    path : path-like
    what : str
        What the file is, for messages (``"robot file"``).

    Returns
    -------
    Any
        The document.

    Raises
    ------
    RobotFileError
        If the file is missing, unreadable, too large or not valid YAML; the message says where.
    """
    p = Path(path)
    if not p.is_file():
        raise RobotFileError(f"{p}: no such {what}" if not p.exists()
                             else f"{p}: is a folder; expected a {what}")
    try:
        if p.stat().st_size > MAX_YAML_BYTES:
            raise RobotFileError(f"{p}: {p.stat().st_size} bytes; a {what} has at most "
                                 f"{MAX_YAML_BYTES} bytes")
        text = p.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise RobotFileError(f"{p}: cannot read {what}: not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise RobotFileError(f"{p}: cannot read {what} ({exc.strerror or exc})") from exc
    import yaml

    try:
        return yaml.load(text, Loader=_loader())  # a SafeLoader: no object tags
    except _TooLarge as exc:
        raise RobotFileError(f"{p}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None)
        why = f" ({clip(str(problem))})" if problem else ""
        raise RobotFileError(f"{p}: not valid YAML{where}{why}") from None
    except RecursionError:
        raise RobotFileError(f"{p}: not valid YAML (nested too deeply)") from None
    except (ValueError, TypeError, AttributeError, OverflowError) as exc:
        # A value whose explicit tag it does not fit (``!!int 1.5``, ``!!float x``).
        raise RobotFileError(f"{p}: not valid YAML (a tagged value: {clip(str(exc))})") \
            from None



# -------------------------------------------------------------------- fields
def plain_number(v: Any) -> Any:
    """A plain Python number for YAML (ints stay ints)."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    f = float(v)
    return f


def write_yaml(path: PathLike, data: Mapping[str, Any]) -> None:
    import yaml

    with atomic_write(path) as fh:
        yaml.safe_dump(to_json_types(data), fh, sort_keys=False, default_flow_style=None, width=100)


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = MAX_QUOTE
_REPR.maxlist = _REPR.maxdict = _REPR.maxtuple = _REPR.maxset = 4
_REPR.maxlevel = 2


def clip(text: str) -> str:
    return text if len(text) <= MAX_QUOTE else text[: MAX_QUOTE - 3] + "..."


def quote(v: Any) -> str:
    """``repr(v)`` for a message, at most :data:`MAX_QUOTE` characters whatever ``v`` holds."""
    return clip(_REPR.repr(v))


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_fields(d: Mapping[Any, Any], allowed: Sequence[str], where: str) -> None:
    """Every key of ``d`` is one of ``allowed``; an unknown one is named with its closest."""
    for key in d:
        if isinstance(key, str) and key in allowed:
            continue
        close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
        hint = (f"did you mean {close[0]!r}?" if close
                else f"expected one of {', '.join(allowed)}")
        raise RobotFileError(f"{where}: unknown field {quote(key)}; {hint}")


def mapping_field(v: Any, where: str, fields: Sequence[str]) -> Mapping[str, Any]:
    """``v`` as a mapping whose keys are all in ``fields`` (None counts as empty)."""
    if v is None:
        return {}
    if not isinstance(v, Mapping):
        raise RobotFileError(f"{where} must be a mapping of {', '.join(fields)}, got {quote(v)}")
    check_fields(v, fields, where)
    return v


def float_field(d: Mapping[str, Any], key: str, where: str, *, default: float | None = None,
           allow_missing: bool = False) -> float:
    if key not in d or (d[key] is None and (default is not None or allow_missing)):
        if default is not None:
            return default
        if allow_missing:
            return math.nan
        raise RobotFileError(f"{where}: missing field '{key}'")
    v = d[key]
    if not is_number(v):
        raise RobotFileError(f"{where}: field '{key}' must be a number, got {quote(v)}")
    try:
        x = float(v)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise RobotFileError(f"{where}: field '{key}' must be finite, got {quote(v)}")
    return x


def bool_field(d: Mapping[str, Any], key: str, where: str) -> bool:
    v = d.get(key, False)
    if not isinstance(v, bool):
        raise RobotFileError(f"{where}: field '{key}' must be true or false, got {quote(v)}")
    return v


def name_field(v: Any, where: str) -> str:
    if isinstance(v, bool) or not isinstance(v, (str, int, float)):
        raise RobotFileError(f"{where}: field 'name' must be a string, got {quote(v)}")
    text = str(v)
    if not text.strip():
        raise RobotFileError(f"{where}: field 'name' must not be empty")
    return text


def number_matrix(rows: Any, where: str) -> Array:
    if not isinstance(rows, Sequence) or isinstance(rows, (str, bytes)) or not all(
            isinstance(r, Sequence) and not isinstance(r, (str, bytes)) for r in rows):
        raise RobotFileError(f"{where} must be a list of rows of numbers, got {quote(rows)}")
    bad = [v for r in rows for v in r if not is_number(v)]
    if bad:
        raise RobotFileError(f"{where} must hold numbers only, got {quote(bad[0])}")
    if len({len(r) for r in rows}) > 1:
        raise RobotFileError(f"{where}: rows of different lengths")
    if not rows:
        return np.zeros((0, 0))
    try:
        return np.array(rows, dtype=float).reshape(len(rows), -1)
    except OverflowError:
        raise RobotFileError(f"{where} must hold finite numbers") from None
