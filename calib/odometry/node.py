"""The streaming odometry node: one message in, odometry with covariance out.

:class:`OdometryNode` wraps the filterpy filter of :mod:`calib.odometry.ekf` for messages as a
robot (or a log replay) delivers them:

- an :class:`EncoderSample` (stamp and raw counter values) ends an encoder interval: the
  filter predicts to its stamp and fuses the wheel increments and the gyro's mean rate over the
  interval (:mod:`calib.odometry.gyro`: the interpolant of the samples, which needs the first
  gyro sample at or after the encoder stamp). Without a gyro the node returns the
  :class:`Odometry` at that stamp at once; with one, the sample waits for that gyro sample (one
  gyro period at most) and the gyro message returns it; if the next encoder sample comes first,
  the waiting one is fused with the gyro samples so far. :meth:`OdometryNode.flush` fuses a
  waiting sample at the end of a stream. The first sample starts the odom frame (at
  ``start_pose``, the identity by default).
- a :class:`GyroSample` is buffered for the interval it falls in.
- an interval longer than the configuration's ``max_interval_s`` is a gap: the filter predicts
  across it only (its covariance grows), its increment and gyro samples are not fused (the
  constant-twist model does not hold over it), and the gap is counted.
- an encoder or gyro stamp equal to (duplicate) or earlier than (out of order) the previous
  one of its stream is dropped and counted, and so is a gyro sample stamped at or before the last
  fused encoder sample (late: its interval is closed).
- with ``counter_bits`` (16 or 32) the raw counters are unwrapped: each step is taken modulo
  ``2**bits`` into ``[-2**(bits-1), 2**(bits-1))`` (so a counter must move less than half its
  range between samples), as :func:`calib.io.counters.unwrap_counter` does for a whole log.

:func:`run_odometry` replays a :class:`calib.runlog.RunLog` through a node, message by message
in stamp order (a gyro sample before an encoder sample of the same stamp), and returns an
:class:`calib.odometry.runs.OdometryRun`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from calib import kinematics
from calib.errors import InputError
from calib.odometry.ekf import OdometryConfig, OdometryEKF, make_filter
from calib.odometry.gyro import interval_rate
from calib.odometry.runs import (
    GyroEvent,
    OdometryRun,
    OdometrySummary,
    SlipEvent,
    check_gyro,
    check_log,
    group_gyro_events,
    group_slip_events,
    intervals_of,
)
from calib.odometry.track import OdometryTrack
from calib.runlog import RunLog
from calib.types import Array, BoolArray, IntArray

__all__ = ["EncoderSample", "GyroSample", "Odometry", "OdometryNode", "run_odometry"]


@dataclass(frozen=True)
class EncoderSample:
    """One encoder message.

    Attributes
    ----------
    t : float
        Stamp, s.
    counts : tuple of int
        Raw counter values in the counter's sign, one per wheel in the robot's order.
    """

    t: float
    counts: tuple[int, ...]


@dataclass(frozen=True)
class GyroSample:
    """One gyro message: stamp (s) and yaw rate (rad/s)."""

    t: float
    rate_radps: float


@dataclass(frozen=True)
class Odometry:
    """The estimate at an encoder stamp.

    Attributes
    ----------
    t : float
        Stamp, s.
    pose : ndarray, shape (3,)
        ``(x, y, theta)`` in the odom frame, m, m, rad.
    twist : ndarray, shape (3,)
        Body twist ``(vx, vy, omega)``, m/s, m/s, rad/s.
    pose_cov, twist_cov : ndarray, shape (3, 3)
    gap : bool
        The interval ending here was a gap (predicted only).
    gated : ndarray of bool, shape (n,)
        Wheels the slip gate down-weighted in this interval.
    """

    t: float
    pose: Array
    twist: Array
    pose_cov: Array
    twist_cov: Array
    gap: bool
    gated: BoolArray


def _stamp(t: float, what: str) -> float:
    v = float(t)
    if not math.isfinite(v):
        raise InputError(f"{what} stamp must be finite, got {t!r}")
    return v


class OdometryNode:
    """Streaming odometry over encoder and gyro messages (see the module docstring).

    Parameters
    ----------
    config : OdometryConfig
    counter_bits : {16, 32} or None
        Width of a wrapping counter register; None: counts are taken as cumulative.
    start_pose : array_like, shape (3,)
        Pose of the first encoder sample in the odom frame.
    """

    def __init__(self, config: OdometryConfig, *, counter_bits: int | None = None,
                 start_pose: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        if not isinstance(config, OdometryConfig):
            raise InputError("OdometryNode needs an OdometryConfig")
        if counter_bits is not None and counter_bits not in (16, 32):
            raise InputError(f"counter_bits must be 16 or 32, got {counter_bits!r}")
        self.config = config
        self.counter_bits = counter_bits
        self._start = np.asarray(start_pose, dtype=float)
        config.initial_state(self._start)  # validates the start pose
        self._filter: OdometryEKF | None = None
        self._enc_t = -math.inf  # last encoder stamp received
        self._gyro_t = -math.inf  # last gyro stamp accepted
        self._raw: IntArray | None = None  # last raw counts received
        self._cum: IntArray | None = None  # their unwrapped value
        self._t_done = -math.inf  # last encoder stamp fused (start of the open interval)
        self._cum_done: IntArray | None = None
        self._pending: tuple[float, IntArray] | None = None  # end of the open interval
        self._anchor: tuple[float, float] | None = None  # last gyro sample <= _t_done
        self._buf: list[tuple[float, float]] = []  # gyro samples after _t_done
        self._k = 0
        self._summary = OdometrySummary()
        self._gated: list[tuple[int, int, float, float, float]] = []
        self._gyro_gated: list[tuple[int, float, float, float]] = []
        self._distance = 0.0
        self._latest: Odometry | None = None

    # ---------------------------------------------------------------- views
    @property
    def filter(self) -> OdometryEKF | None:
        """The filterpy filter (None before the first encoder sample)."""
        return self._filter

    @property
    def latest(self) -> Odometry | None:
        """The last odometry returned (None before the first encoder sample)."""
        return self._latest

    @property
    def pending(self) -> float | None:
        """Stamp of an encoder sample waiting for the gyro sample that closes its interval."""
        return None if self._pending is None else self._pending[0]

    @property
    def slip_events(self) -> tuple[SlipEvent, ...]:
        """Slip events so far."""
        if not self._gated:
            return ()
        a = np.array(self._gated)
        return group_slip_events(a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), a[:, 2],
                                 a[:, 3], a[:, 4], self.config.robot.wheel_names)

    @property
    def gyro_events(self) -> tuple[GyroEvent, ...]:
        """Stretches in which the gate down-weighted the gyro, so far."""
        if not self._gyro_gated:
            return ()
        a = np.array(self._gyro_gated)
        return group_gyro_events(a[:, 0].astype(np.int64), a[:, 1], a[:, 2], a[:, 3])

    @property
    def summary(self) -> OdometrySummary:
        """Counters, slip and gyro events and travelled distance so far."""
        return replace(self._summary, gated_samples=len(self._gated),
                       slip_events=self.slip_events, gyro_gated_samples=len(self._gyro_gated),
                       gyro_events=self.gyro_events, distance_m=self._distance)

    # ---------------------------------------------------------------- messages
    def push(self, message: EncoderSample | GyroSample) -> Odometry | None:
        """Take one message; the odometry it completes, if any.

        An encoder sample completes its own interval at once without a gyro; with one, when the
        gyro sample at or after its stamp arrives (or, failing that, the next encoder sample).
        Dropped messages (duplicate, out of order, late) return None.
        """
        if isinstance(message, EncoderSample):
            return self.encoder(message.t, message.counts)
        if isinstance(message, GyroSample):
            return self.gyro(message.t, message.rate_radps)
        raise InputError(f"unknown message type {type(message).__name__}")

    def _count(self, **increments: int) -> None:
        s = self._summary
        self._summary = replace(s, **{k: getattr(s, k) + v for k, v in increments.items()})

    def gyro(self, t: float, rate_radps: float) -> Odometry | None:
        """Take a gyro sample (stamp in s, yaw rate in rad/s); the odometry it completes."""
        t = _stamp(t, "gyro")
        rate = float(rate_radps)
        if not math.isfinite(rate):
            raise InputError(f"gyro rate must be finite, got {rate_radps!r}")
        self._count(messages=1, gyro=1)
        if t == self._gyro_t:
            self._count(dropped_duplicate=1)
            return None
        if t < self._gyro_t:
            self._count(dropped_out_of_order=1)
            return None
        if self._filter is not None and t <= self._t_done:
            self._count(dropped_late_gyro=1)
            return None
        self._gyro_t = t
        if self.config.gyro is None:
            return None
        if self._filter is None:  # before the first encoder sample: only the last one matters
            self._count(gyro_unused=1)
            self._anchor = (t, rate)
            return None
        self._buf.append((t, rate))
        if self._pending is not None and t >= self._pending[0]:
            return self._close()
        return None

    def _unwrap(self, counts: Sequence[int] | IntArray) -> IntArray:
        n = self.config.n_wheels
        raw_f = np.asarray(counts, dtype=float).reshape(-1)
        if raw_f.shape != (n,) or not np.all(np.isfinite(raw_f)) or \
                not np.all(np.floor(raw_f) == raw_f):
            raise InputError(f"encoder counts must be {n} integers, got {counts!r}")
        raw = raw_f.astype(np.int64)
        bits = self.counter_bits
        if bits is None:
            return raw
        full = np.int64(1) << bits
        half = full // 2
        if np.any(raw < -half) or np.any(raw >= full):
            raise InputError(f"encoder counts {raw.tolist()} are outside a {bits}-bit "
                             f"counter's range [{-half}, {full - 1}]")
        if self._raw is None or self._cum is None:
            return raw
        step = np.mod(raw - self._raw + half, full) - half
        return self._cum + step

    def encoder(self, t: float, counts: Sequence[int] | IntArray) -> Odometry | None:
        """Take an encoder sample (stamp in s, raw counts); the odometry it completes."""
        t = _stamp(t, "encoder")
        self._count(messages=1, encoder=1)
        if t == self._enc_t:
            self._count(dropped_duplicate=1)
            return None
        if t < self._enc_t:
            self._count(dropped_out_of_order=1)
            return None
        cum = self._unwrap(counts)
        self._enc_t = t
        self._raw = np.asarray(counts, dtype=float).reshape(-1).astype(np.int64)
        self._cum = cum
        if self._filter is None:
            f = self._filter = make_filter(self.config, self._start)
            self._t_done, self._cum_done = t, cum
            first = Odometry(t, f.pose, f.twist, f.pose_cov, f.twist_cov, False,
                             np.zeros(self.config.n_wheels, dtype=bool))
            self._latest = first
            return first
        out: Odometry | None = None
        if self._pending is not None:  # no closing gyro sample came: fuse what there is
            out = self._close()
        self._pending = (t, cum)
        if self.config.gyro is None or any(s >= t for s, _ in self._buf):
            out = self._close()
        return out

    def flush(self) -> Odometry | None:
        """Fuse a waiting encoder sample with the gyro samples so far (end of a stream)."""
        return self._close() if self._pending is not None else None

    def _close(self) -> Odometry:
        """Fuse the open interval ``(_t_done, pending]``."""
        f, pending, cum0 = self._filter, self._pending, self._cum_done
        assert f is not None and pending is not None and cum0 is not None
        cfg = self.config
        t0 = self._t_done
        t1, cum1 = pending
        dt = t1 - t0
        dphi = kinematics.ticks_to_angles(cum1 - cum0, cfg.robot.ticks_per_rev,
                                          cfg.robot.encoder_sign)
        gap = dt > cfg.max_interval_s
        inside = [g for g in self._buf if g[0] <= t1]
        later = [g for g in self._buf if g[0] > t1]
        rate = None
        if gap:
            self._count(gaps=1, gyro_unused=len(inside))
        elif cfg.gyro is not None:
            closing = later[:1] if not (inside and inside[-1][0] == t1) else []
            knots = ([self._anchor] if self._anchor is not None else []) + inside + closing
            rate = interval_rate(t0, t1, knots)
        before = f.pose
        if rate is None:
            info = f.step(dphi, dt, gap=gap)
        else:
            info = f.step(dphi, dt, rate[0], rate[1], gap=gap)
        for w in np.flatnonzero(info.gated):
            self._gated.append((self._k, int(w), t0, t1, float(info.d2[w])))
        if info.gyro_gated:
            self._gyro_gated.append((self._k, t0, t1, info.gyro_d2))
        self._k += 1
        after = f.pose
        self._distance += math.hypot(after[0] - before[0], after[1] - before[1])
        if inside:
            self._anchor = inside[-1]
        self._buf = later
        self._t_done, self._cum_done, self._pending = t1, cum1, None
        out = Odometry(t1, after, f.twist, f.pose_cov, f.twist_cov, gap, info.gated)
        self._latest = out
        return out


def run_odometry(log: RunLog, config: OdometryConfig, *,
                 start_pose: ArrayLike = (0.0, 0.0, 0.0)) -> OdometryRun:
    """Run the streaming node (the filterpy path) over a whole log.

    Parameters
    ----------
    log : RunLog
        Encoder ticks (cumulative) and, if the configuration fuses it, gyro samples; wheels are
        matched to the robot by name.
    config : OdometryConfig
    start_pose : array_like, shape (3,)
        Pose of the first encoder sample.

    Returns
    -------
    OdometryRun
        The track at every encoder sample and the node's summary.

    Raises
    ------
    WheelMismatchError, InputError
        A log whose wheels do not match the robot, or with fewer than 2 encoder samples.
    """
    log = check_log(log, config)
    check_gyro(log, config, intervals_of(log, config))
    node = OdometryNode(config, start_pose=start_pose)
    n_enc = log.enc_t.size
    use_gyro = config.gyro is not None and log.gyro_t.size > 0
    stamps = np.concatenate([log.enc_t, log.gyro_t]) if use_gyro else log.enc_t
    kind = np.concatenate([np.ones(n_enc, dtype=np.int64),
                           np.zeros(log.gyro_t.size if use_gyro else 0, dtype=np.int64)])
    order = np.lexsort((kind, stamps))  # by stamp, a gyro sample first on a tie
    ticks = log.ticks.astype(np.int64)
    t_out, pose, twist = np.empty(n_enc), np.empty((n_enc, 3)), np.empty((n_enc, 3))
    pcov, tcov = np.empty((n_enc, 3, 3)), np.empty((n_enc, 3, 3))
    j = 0

    def keep(o: Odometry | None) -> None:
        nonlocal j
        if o is None:
            return
        t_out[j], pose[j], twist[j], pcov[j], tcov[j] = (o.t, o.pose, o.twist, o.pose_cov,
                                                          o.twist_cov)
        j += 1

    for i in order:
        if kind[i]:
            keep(node.encoder(float(stamps[i]), ticks[i]))
        else:
            keep(node.gyro(float(stamps[i]), float(log.gyro_z[i - n_enc])))
    keep(node.flush())
    track = OdometryTrack(t_out[:j], pose[:j], twist[:j], pcov[:j], tcov[:j])
    return OdometryRun(track, node.summary)
