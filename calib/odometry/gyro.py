"""The gyro's measurement of an encoder interval: the mean yaw rate over it.

The filter's twist is the mean twist of an encoder interval ``(t0, t1]``, so the gyro has to say
what the yaw rate was *on average over that interval*. A gyro samples the instantaneous rate at
its own stamps; averaging the samples that fall in the interval dates the measurement to their
mean stamp (a 200 Hz gyro on 100 Hz encoders: 2.5 ms after the interval's middle, a bias of
2.5 ms times the yaw acceleration, which showed as a pose NEES of 10 to 100 in simulation).
Instead the rate is the piecewise-linear interpolant of the *knots*: the last sample at or
before ``t0`` (the anchor), the samples inside the interval and the first sample at or after
``t1`` (the closing sample, when it has arrived before the next encoder sample), held constant
beyond the first and last knot; its mean over the interval is the measurement.

Its variance is ``sigma^2 * spacing / dt`` with ``spacing`` the mean spacing of the knots
(``dt`` for a single knot): neighbouring intervals share knots, and this is the share of the
long-run heading variance (each sample weighs the mean spacing in the integrated heading)
that falls on one interval; for a 200 Hz gyro on 100 Hz encoders it is ``sigma^2 / 2``.

An interval gets a gyro measurement when it holds a sample, or when both an anchor and a closing
sample bracket it. :func:`interval_rate` is the streaming node's per-interval form and
:func:`interval_rates` the whole-log form of the batched path; they agree to rounding.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from calib.types import Array, IntArray

__all__ = ["interval_rate", "interval_rates"]


def _partial(sa: float, va: float, sb: float, vb: float, u0: float, u1: float) -> float:
    """Integral over ``[u0, u1]`` (inside ``[sa, sb]``) of the line through two knots."""
    slope = (vb - va) / (sb - sa)
    return 0.5 * ((va + slope * (u0 - sa)) + (va + slope * (u1 - sa))) * (u1 - u0)


def interval_rate(t0: float, t1: float,
                  knots: Sequence[tuple[float, float]]) -> tuple[float, float] | None:
    """Mean yaw rate over ``[t0, t1]`` from the knots of one interval.

    Parameters
    ----------
    t0, t1 : float
        Interval start and end, s.
    knots : sequence of (float, float)
        ``(stamp, rate)`` in stamp order: at most one at or before ``t0`` (the anchor), the
        samples in ``(t0, t1]``, at most one after ``t1`` (the closing sample).

    Returns
    -------
    (float, float) or None
        The mean rate (rad/s) and the knot spacing (s); None when the knots do not give the
        interval a measurement (no sample inside and not bracketed).
    """
    ks = list(knots)
    inside = [(s, v) for s, v in ks if t0 < s <= t1]
    anchor = ks[0] if ks and ks[0][0] <= t0 else None
    closing = ks[-1] if ks and ks[-1][0] > t1 else None
    if not inside:
        if anchor is None or closing is None:
            return None
        total = _partial(anchor[0], anchor[1], closing[0], closing[1], t0, t1)
    else:
        s0, v0 = inside[0]
        if anchor is None:
            total = v0 * (s0 - t0)
        else:
            total = _partial(anchor[0], anchor[1], s0, v0, t0, s0)
        for (sa, va), (sb, vb) in itertools.pairwise(inside):
            total += 0.5 * (va + vb) * (sb - sa)
        sl, vl = inside[-1]
        if closing is None:
            total += vl * (t1 - sl)
        else:
            total += _partial(sl, vl, closing[0], closing[1], sl, t1)
    dt = t1 - t0
    spacing = (ks[-1][0] - ks[0][0]) / (len(ks) - 1) if len(ks) > 1 else dt
    return total / dt, spacing


def interval_rates(t: Array, gyro_t: Array, gyro_z: Array) -> tuple[Array, Array]:
    """:func:`interval_rate` of every encoder interval of a log.

    The closing sample of interval ``k`` is the first sample after ``t[k + 1]`` if it is not
    later than ``t[k + 2]`` (the streaming node has it when the next encoder sample arrives; for
    the last interval, any later sample) and no sample falls exactly on ``t[k + 1]`` (the node
    closes the interval on that one).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Encoder stamps, s, strictly increasing.
    gyro_t, gyro_z : ndarray, shape (K,)
        Gyro stamps (s, strictly increasing) and rates (rad/s).

    Returns
    -------
    mean : ndarray, shape (N - 1,)
        rad/s; 0 where an interval has no gyro measurement.
    spacing : ndarray, shape (N - 1,)
        Knot spacing, s; 0 where an interval has no gyro measurement.
    """
    n_int = t.size - 1
    mean, spacing = np.zeros(n_int), np.zeros(n_int)
    n_g = gyro_t.size
    if n_g == 0 or n_int < 1:
        return mean, spacing
    t0, t1 = t[:-1], t[1:]
    t2 = np.append(t[2:], np.inf)
    a = np.searchsorted(gyro_t, t0, side="right") - 1  # anchor (last <= t0), -1: none
    lo = a + 1  # first inside
    hi = np.searchsorted(gyro_t, t1, side="right")  # one past the last inside
    count = hi - lo
    has_a = a >= 0
    ci = np.minimum(hi, n_g - 1)
    ends_on_t1 = (count > 0) & (gyro_t[np.clip(hi - 1, 0, n_g - 1)] == t1)
    has_c = (hi < n_g) & (gyro_t[ci] <= t2) & ~ends_on_t1
    valid = (count > 0) | (has_a & has_c)
    first = np.where(has_a, a, lo)
    last = np.where(has_c, hi, hi - 1)

    def partial(ia: IntArray, ib: IntArray, u0: Array, u1: Array) -> Array:
        sa, va, sb, vb = gyro_t[ia], gyro_z[ia], gyro_t[ib], gyro_z[ib]
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = (vb - va) / (sb - sa)
        return 0.5 * ((va + slope * (u0 - sa)) + (va + slope * (u1 - sa))) * (u1 - u0)

    total = np.zeros(n_int)
    ins = valid & (count > 0)
    bracket = valid & (count == 0)
    ai, ci_ = np.maximum(a, 0), np.minimum(hi, n_g - 1)
    li, ri = np.minimum(lo, n_g - 1), np.clip(hi - 1, 0, n_g - 1)
    # no sample inside: the line from the anchor to the closing sample
    total = np.where(bracket, partial(ai, ci_, t0, t1), total)
    # head: from t0 to the first sample inside
    head = np.where(has_a, partial(ai, li, t0, gyro_t[li]), gyro_z[li] * (gyro_t[li] - t0))
    # trapezoids between samples inside (segment j -> j + 1 with both inside one interval)
    k_of = np.searchsorted(t, gyro_t, side="left") - 1  # interval of each sample (if inside)
    seg = np.flatnonzero((k_of[:-1] == k_of[1:]) & (k_of[:-1] >= 0) & (k_of[:-1] < n_int))
    mids = np.zeros(n_int)
    np.add.at(mids, k_of[seg], 0.5 * (gyro_z[seg] + gyro_z[seg + 1])
              * (gyro_t[seg + 1] - gyro_t[seg]))
    # tail: from the last sample inside to t1
    tail = np.where(has_c, partial(ri, ci_, gyro_t[ri], t1), gyro_z[ri] * (t1 - gyro_t[ri]))
    total = np.where(ins, head + mids + tail, total)
    dt = t1 - t0
    m_knots = last - first + 1
    with np.errstate(divide="ignore", invalid="ignore"):
        sp = np.where(m_knots > 1, (gyro_t[np.clip(last, 0, n_g - 1)]
                                    - gyro_t[np.clip(first, 0, n_g - 1)])
                      / np.maximum(m_knots - 1, 1), dt)
    mean[valid] = total[valid] / dt[valid]
    spacing[valid] = sp[valid]
    return mean, spacing
