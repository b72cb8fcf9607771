"""Tick counters that wrap: the one unwrapper (the CSV reader and the simulator's tests use it).

A counter register of 16 or 32 bits wraps around; a log that stores the raw register values
(CSV) is unwrapped when the reader is told the width (``counter_bits``, ``--counter-bits``).
Without the width, a jump larger than half a 16- or 32-bit range between two samples, with every
value inside that range, is reported as a wrap instead of being read as motion.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from calib.errors import InputError, LogFormatError
from calib.types import IntArray

__all__ = ["COUNTER_BITS", "check_counter_bits", "unwrap_counter"]

#: Register widths a counter may have.
COUNTER_BITS = (16, 32)


def check_counter_bits(counter_bits: int | None) -> None:
    """Check a ``counter_bits`` option.

    Raises
    ------
    InputError
        Unless it is None or one of :data:`COUNTER_BITS`.
    """
    if counter_bits is not None and counter_bits not in COUNTER_BITS:
        raise InputError(f"counter_bits must be 16 or 32, got {counter_bits!r}")


def unwrap_counter(raw: ArrayLike, counter_bits: int | None,
                   source: str = "<log>") -> IntArray:
    """Cumulative ticks from counter values that may wrap; axis 0 is time.

    Parameters
    ----------
    raw : array_like of int, shape (N,) or (N, n)
        Counter values as logged, signed or unsigned; one column per wheel.
    counter_bits : {16, 32} or None
        Counter width. With it, every step is taken modulo ``2**bits`` into
        ``[-2**(bits-1), 2**(bits-1))`` and the first value kept. Without it the values are
        taken as they are, but a step larger than half a 16-bit (32-bit) range with every value
        within that range is reported as a wrap.
    source : str
        File name for messages.

    Returns
    -------
    ndarray of int64, shape of ``raw``
        Starting at ``raw[0]``.

    Raises
    ------
    InputError
        A ``counter_bits`` other than None, 16 or 32.
    LogFormatError
        A value outside the counter range, or a wrap without ``counter_bits``.
    """
    check_counter_bits(counter_bits)
    raw = np.asarray(raw).astype(np.int64)
    if raw.shape[0] < 2:
        return raw.copy()
    cols = raw.reshape(raw.shape[0], -1)
    step = np.diff(cols, axis=0)
    if counter_bits is None:
        for bits in COUNTER_BITS:
            half = 2 ** (bits - 1)
            in_range = cols.min() >= -half and cols.max() < 2 * half
            big = np.abs(step) > half
            if in_range and big.any():
                i, j = np.argwhere(big)[0]
                raise LogFormatError(
                    f"{source}: wheel {j + 1} jumps by {int(step[i, j])} ticks between rows "
                    f"{i + 1} and {i + 2} ({int(cols[i, j])} -> {int(cols[i + 1, j])}), more "
                    f"than half a {bits}-bit counter's range; if the counter wraps, pass "
                    f"--counter-bits {bits} (counter_bits={bits})"
                )
        return raw.copy()
    full = 2**counter_bits
    half = full // 2
    bad = (cols < -half) | (cols >= full)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise LogFormatError(
            f"{source}: tick value {int(cols[i, j])} at row {i + 1} is outside a "
            f"{counter_bits}-bit counter's range [{-half}, {full - 1}]; expected --counter-bits "
            "to match the counter"
        )
    step = (step + half) % full - half
    out = np.empty_like(cols)
    out[0] = cols[0]
    np.cumsum(step, axis=0, out=out[1:])
    out[1:] += cols[0]
    return out.reshape(raw.shape)
