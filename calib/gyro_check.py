"""Is this gyro the robot's, in rad/s, upright and on the encoders' clock? Checks before use.

A yaw gyro that is mounted upside down, logs degrees per second, reads zeros, or is stamped on
another clock does not give a noisy heading but a wrong one, and a filter that fuses it reports
a confident wrong pose. Both users of a gyro judge it against the wheels first:

- ``omnical calibrate --gyro`` (:func:`calib.estimate.problem.check_gyro_turn`) compares the
  gyro's heading change between pose fixes with the nominal robot's;
- ``omnical odom`` (:func:`calib.odometry.runs.check_gyro`) compares it with the calibrated
  robot's over windows of the log, and the gyro's rate with the wheels' at other time shifts.

:func:`gyro_turn_problem` and :func:`gyro_lag_problem` hold the judgement, so that both name a
fault in the same words.
"""

from __future__ import annotations

import numpy as np

from calib.types import Array

__all__ = [
    "GYRO_LAG_MAX_S",
    "GYRO_LAG_TOLERANCE_S",
    "GYRO_TURN_FACTOR",
    "GYRO_TURN_MIN_RAD",
    "gyro_lag_problem",
    "gyro_turn_problem",
]

#: The gyro's heading change over the wheels' beyond this factor either way is a mistake, not a
#: scale error to estimate.
GYRO_TURN_FACTOR = 1.5

#: Least total turn (rad) of the wheels over the compared windows to judge the gyro by.
GYRO_TURN_MIN_RAD = 1.0

#: Largest time shift (s) between the gyro's rate and the wheels' that is searched.
GYRO_LAG_MAX_S = 2.0

#: Most stamps the shifted comparison evaluates (a longer log is thinned evenly): it costs
#: this many interpolations per shift.
GYRO_LAG_MAX_SAMPLES = 20_000

#: A best-matching shift beyond this (s) is a clock fault, not the gyro's filter delay.
GYRO_LAG_TOLERANCE_S = 0.05

#: The shifted match must correlate at least this well with the wheels' yaw rate.
GYRO_LAG_MIN_CORRELATION = 0.7

#: ... and leave at most this share of the unshifted match's unexplained variance
#: (``1 - corr^2``) ...
GYRO_LAG_MAX_SHARE = 0.25

#: ... by at least this much of the wheels' yaw-rate variance (a smooth motion matches
#: itself well over a short shift; this keeps noise-level differences from counting).
GYRO_LAG_MIN_GAIN = 0.02


def gyro_turn_problem(gyro_turn: Array, wheel_turn: Array) -> str | None:
    """What is wrong with a gyro whose heading changes disagree with the wheels', if anything.

    The gyro's heading change over each window against the wheels', fitted as one slope: a
    negative slope is a gyro mounted upside down (or its axis sign), about 57 is degrees per
    second read as radians, near 0 a gyro that reads nothing, and any slope beyond
    :data:`GYRO_TURN_FACTOR` either way not the small scale error a calibration takes in.

    Parameters
    ----------
    gyro_turn, wheel_turn : ndarray, shape (K,)
        Heading change over each window from the gyro and from the wheels, rad.

    Returns
    -------
    str or None
        The fault in words; None when the gyro agrees, or the wheels turned less than
        :data:`GYRO_TURN_MIN_RAD` in all (too little to judge).
    """
    g = np.asarray(gyro_turn, dtype=float)
    w = np.asarray(wheel_turn, dtype=float)
    if g.size == 0 or float(np.sum(np.abs(w))) < GYRO_TURN_MIN_RAD:
        return None
    slope = float(np.sum(g * w) / np.sum(w * w))
    if slope < 0:
        return (f"the gyro turns the other way than the wheels (its heading change is "
                f"{slope:.3g}x theirs): is it mounted upside down? negate its rate (or its "
                "axis) in the log")
    if abs(slope / np.degrees(1.0) - 1.0) < 0.3:
        return (f"the gyro turns {slope:.3g}x as far as the wheels: its rate looks like degrees "
                "per second; give it in rad/s")
    if slope < 0.05:
        return (f"the gyro turns {slope:.3g}x as far as the wheels, which turned "
                f"{np.degrees(np.sum(np.abs(w))):.0f} deg: it reads (nearly) nothing; check "
                "that it is connected and that this is its yaw axis")
    if not 1.0 / GYRO_TURN_FACTOR <= slope <= GYRO_TURN_FACTOR:
        return (f"the gyro turns {slope:.3g}x as far as the wheels (at most "
                f"{GYRO_TURN_FACTOR:g}x either way is a scale error the calibration "
                "estimates): check the gyro's units and that it belongs to these runs")
    return None


def gyro_lag_problem(t: Array, wheel_rate: Array, gyro_t: Array, gyro_z: Array) -> str | None:
    """A gyro whose rate matches the wheels' only at another time: its stamps are off.

    The wheels' yaw rate at the stamps ``t`` is compared with the gyro's rate interpolated at
    ``t + tau`` for shifts ``tau`` up to :data:`GYRO_LAG_MAX_S` either way (in steps of the
    median spacing of ``t``, with the sign of the correlation free, so an inverted gyro is left
    to :func:`gyro_turn_problem`). A best shift beyond :data:`GYRO_LAG_TOLERANCE_S` that
    matches well and leaves a small share of the unshifted match's unexplained variance is a
    clock fault.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Stamps of the wheels' rate (e.g. encoder interval midpoints), s, increasing.
    wheel_rate : ndarray, shape (N,)
        The wheels' yaw rate there, rad/s.
    gyro_t, gyro_z : ndarray, shape (K,)
        Gyro stamps (s, increasing) and rates (rad/s).

    Returns
    -------
    str or None
        The fault in words; None when the best shift is within the tolerance, the match is
        poor, or the wheels' rate barely varies (nothing to match).
    """
    t = np.asarray(t, dtype=float)
    w = np.asarray(wheel_rate, dtype=float)
    if t.size < 20 or gyro_t.size < 20 or float(np.std(w)) < 0.05:
        return None
    step = float(np.median(np.diff(t)))
    if not step > 0:
        return None
    if t.size > GYRO_LAG_MAX_SAMPLES:  # a long log: every k-th stamp (the shifts stay fine)
        k = -(-t.size // GYRO_LAG_MAX_SAMPLES)
        t, w = t[::k], w[::k]
    n_shift = int(min(GYRO_LAG_MAX_S, 0.25 * (t[-1] - t[0])) / step)
    shifts = np.arange(-n_shift, n_shift + 1) * step
    corr = np.full(shifts.size, np.nan)
    for i, tau in enumerate(shifts):
        ts = t + tau
        inside = (ts >= gyro_t[0]) & (ts <= gyro_t[-1])
        if np.count_nonzero(inside) < max(20, t.size // 2):
            continue
        g = np.interp(ts[inside], gyro_t, gyro_z)
        ww = w[inside]
        if np.std(g) == 0 or np.std(ww) == 0:
            continue
        corr[i] = float(np.corrcoef(g, ww)[0, 1])
    if np.all(np.isnan(corr)):
        return None
    mag = np.abs(corr)
    best = int(np.nanargmax(mag))
    at_zero = float(mag[n_shift]) if np.isfinite(mag[n_shift]) else 0.0
    tau = float(shifts[best])
    left_best, left_zero = 1.0 - mag[best] ** 2, 1.0 - at_zero**2
    if (abs(tau) <= GYRO_LAG_TOLERANCE_S or mag[best] < GYRO_LAG_MIN_CORRELATION
            or left_best > GYRO_LAG_MAX_SHARE * left_zero
            or left_zero - left_best < GYRO_LAG_MIN_GAIN):
        return None
    late = "late" if tau > 0 else "early"
    return (f"the gyro's yaw rate matches the wheels' only when shifted by {-tau:+.2f} s "
            f"(it leaves {100 * left_best:.1f} % of the wheels' yaw-rate variance unexplained, "
            f"{100 * left_zero:.1f} % unshifted): its stamps look "
            f"{abs(tau):.2f} s {late}; put the gyro on the encoders' clock")
