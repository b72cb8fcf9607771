"""Line-oriented text parsing shared by the CSV + TUM and OptiOdom readers.

Numbered lines of a UTF-8 file (a byte-order mark is skipped), the header and the rows of fixed
width, and numbers parsed with a message that says where and what was expected: stamps as exact
decimals to integer nanoseconds, finite floats, whole tick counts. Stamps and counts have ranges
(:data:`MAX_TIME_S`, :data:`MAX_TICKS`) so that every value fits the int64 and float64 arrays
the readers fill.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from decimal import Decimal, InvalidOperation
from pathlib import Path

from calib.errors import LogError, LogFormatError
from calib.io.records import NS_PER_S
from calib.runlog import MAX_POSITION_M

__all__ = ["MAX_TICKS", "MAX_TIME_S", "check_position", "first_line", "parse_float", "parse_int",
           "parse_time_ns", "split_rows", "text_lines"]

#: Largest stamp magnitude in s: int64 nanoseconds reach 9.22e9 s (the year 2262 as an epoch).
MAX_TIME_S = 9_000_000_000
#: Largest tick count magnitude: 2**53, the last integer a float64 holds exactly.
MAX_TICKS = 2**53


def text_lines(path: Path) -> Iterator[tuple[int, str]]:
    """Numbered lines (from 1) of a UTF-8 text file, without line ends.

    Raises
    ------
    LogFormatError
        If the file is not UTF-8 text.
    LogError
        If it cannot be read.
    """
    try:
        with path.open("r", encoding="utf-8-sig", newline="") as fh:
            for k, line in enumerate(fh, start=1):
                yield k, line.rstrip("\r\n")
    except UnicodeDecodeError as exc:
        raise LogFormatError(f"{path}: not a text file ({exc.reason}); expected UTF-8 text") \
            from exc
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from exc


def first_line(lines: Iterable[tuple[int, str]]) -> tuple[int, str] | None:
    """The first non-blank numbered line (a header), consuming ``lines`` up to it, or None."""
    return next(((k, line) for k, line in lines if line.strip()), None)


def split_rows(path: Path, lines: Iterable[tuple[int, str]], n_fields: int, expected: str, *,
               sep: str | None = ",", comment: str | None = None,
               ) -> Iterator[tuple[int, list[str], str]]:
    """The non-blank rows of a table, each split into exactly ``n_fields`` fields.

    Parameters
    ----------
    path : Path
        For messages.
    lines : iterable of (int, str)
        Numbered lines (:func:`text_lines`, possibly after the header).
    n_fields : int
        Fields every row must have.
    expected : str
        The message's rule, e.g. ``"gyro CSV rows must have 2 entries (t, gyro_z)"``; the error
        adds ``", got <count> at line <k>"``.
    sep : str or None
        Field separator; None splits on runs of whitespace.
    comment : str, optional
        Rows starting with it (after leading blanks) are skipped.

    Yields
    ------
    (k, fields, where) : (int, list of str, str)
        Line number, the fields (not stripped) and ``"<path>: line <k>"`` for messages.

    Raises
    ------
    LogFormatError
        For a row with another number of fields.
    """
    for k, line in lines:
        s = line.strip()
        if not s or (comment is not None and s.startswith(comment)):
            continue
        parts = line.split(sep)
        if len(parts) != n_fields:
            raise LogFormatError(f"{path}: {expected}, got {len(parts)} at line {k}")
        yield k, parts, f"{path}: line {k}"


def parse_time_ns(text: str, where: str) -> int:
    """Decimal seconds (``12.34``, ``1.2e-3``) to integer ns, exactly, rounded half-even.

    Raises
    ------
    LogFormatError
        If ``text`` is not a finite number.
    """
    try:
        d = Decimal(text.strip())
    except InvalidOperation:
        raise LogFormatError(f"{where}: time {_clip(text.strip())!r} is not a number") from None
    if not d.is_finite():
        raise LogFormatError(f"{where}: time {text.strip()!r}; expected finite numbers")
    if abs(d) > MAX_TIME_S:
        raise LogFormatError(
            f"{where}: time {_clip(text.strip())} s is out of range (more than {MAX_TIME_S:.3g} s "
            "from 0); expected seconds: are the stamps in milliseconds, microseconds or "
            "nanoseconds?"
        )
    return int((d * NS_PER_S).to_integral_value())


def parse_float(text: str, what: str, where: str) -> float:
    """A finite float; ``what`` and ``where`` name it in the message.

    Raises
    ------
    LogFormatError
        If ``text`` is not a number, or is NaN or infinite.
    """
    try:
        x = float(text)
    except ValueError:
        raise LogFormatError(f"{where}: {what} {_clip(text.strip())!r} is not a number") from None
    if not math.isfinite(x):
        raise LogFormatError(f"{where}: {what} is {_clip(text.strip())}; expected finite numbers")
    return x


def parse_int(text: str, what: str, where: str) -> int:
    """A whole number, also written as a float (``12``, ``12.0``, ``1.2e1``).

    Raises
    ------
    LogFormatError
        If ``text`` is not a finite number or not whole.
    """
    s = text.strip()
    try:
        n = int(s)
    except ValueError:
        x = parse_float(s, what, where)
        if x != math.floor(x):
            raise LogFormatError(f"{where}: {what} {_clip(s)!r} is not an integer; expected "
                                 "whole ticks") from None
        n = int(x)
    if abs(n) > MAX_TICKS:
        raise LogFormatError(f"{where}: {what} {_clip(s)} is out of range; expected at most "
                             f"2^53 ({MAX_TICKS:.3g}) in magnitude")
    return n


def check_position(x: float, y: float, where: str) -> None:
    """A ground-truth position within :data:`calib.runlog.MAX_POSITION_M` (m) on each axis.

    Raises
    ------
    LogFormatError
        Naming the value and where it is.
    """
    for axis, v in (("x", x), ("y", y)):
        if abs(v) > MAX_POSITION_M:
            raise LogFormatError(f"{where}: position {axis} = {v:g} m is out of range; expected "
                                 f"at most {MAX_POSITION_M:g} m (a corrupt sample, or another "
                                 "unit?)")


def _clip(text: str, width: int = 40) -> str:
    """``text`` cut to ``width`` characters for a message."""
    return text if len(text) <= width else text[: width - 3] + "..."
