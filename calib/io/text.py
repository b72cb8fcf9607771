"""Line-oriented text parsing shared by the CSV + TUM and OptiOdom readers.

Numbered lines of a UTF-8 file, the header and the rows of fixed width, and numbers parsed with a
message that says where and what was expected: stamps as exact decimals to integer nanoseconds,
finite floats, whole tick counts.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from decimal import Decimal, InvalidOperation
from pathlib import Path

from calib.errors import LogError, LogFormatError
from calib.io.records import NS_PER_S

__all__ = ["first_line", "parse_float", "parse_int", "parse_time_ns", "split_rows",
           "text_lines"]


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
        with path.open("r", encoding="utf-8", newline="") as fh:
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
        raise LogFormatError(f"{where}: time {text.strip()!r} is not a number") from None
    if not d.is_finite():
        raise LogFormatError(f"{where}: time {text.strip()!r}; expected finite numbers")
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
        raise LogFormatError(f"{where}: {what} {text.strip()!r} is not a number") from None
    if not math.isfinite(x):
        raise LogFormatError(f"{where}: {what} is {text.strip()}; expected finite numbers")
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
        return int(s)
    except ValueError:
        pass
    x = parse_float(s, what, where)
    if x != math.floor(x):
        raise LogFormatError(f"{where}: {what} {s!r} is not an integer; expected whole ticks")
    return int(x)
