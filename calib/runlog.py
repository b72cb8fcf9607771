"""One logged run in memory: encoder stamps and cumulative ticks, ground truth, optional gyro.

Every reader in :mod:`calib.io` returns :class:`RunLog` values and every writer takes them, so
estimators, the simulator and the command line share one representation whatever the file format.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calib.errors import LogFormatError, TimestampError, WheelMismatchError
from calib.types import Array

#: Largest ground-truth position magnitude (m, beyond UTM or any other map frame), heading
#: magnitude (rad, continuous) and gyro rate magnitude (rad/s) a run may hold: a larger value is
#: a corrupt sample, and would overflow the estimators' arithmetic.
MAX_POSITION_M = 1e9
MAX_HEADING_RAD = 1e9
MAX_GYRO_RADPS = 1e9


def _check_range(values: Array, limit: float, what: str, source: str) -> None:
    bad = np.abs(values) > limit
    if np.any(bad):
        k = int(np.argwhere(bad)[0][0])
        raise LogFormatError(
            f"{source}: {what} {float(values.reshape(values.shape[0], -1)[k].max()):.6g} at "
            f"sample {k + 1} is out of range; expected at most {limit:g} in magnitude (a "
            "corrupt sample, or another unit?)"
        )


def _check_stamps(t: Array, what: str, source: str) -> None:
    if t.ndim != 1:
        raise LogFormatError(f"{source}: {what} stamps must be one-dimensional")
    if not np.all(np.isfinite(t)):
        raise TimestampError(f"{source}: {what} stamps contain NaN or infinite values")
    if t.size > 1:
        d = np.diff(t)
        if np.any(d == 0):
            k = int(np.argmax(d == 0))
            raise TimestampError(
                f"{source}: duplicate {what} stamp {t[k]:.9f} s at sample {k + 1}; "
                "expected strictly increasing time"
            )
        if np.any(d < 0):
            k = int(np.argmax(d < 0))
            raise TimestampError(
                f"{source}: {what} time goes backwards at sample {k + 1} "
                f"({t[k]:.9f} s -> {t[k + 1]:.9f} s); expected strictly increasing time"
            )


@dataclass(frozen=True)
class RunLog:
    """A logged run. Validated on construction.

    Attributes
    ----------
    name : str
        Run name (file stem, OptiOdom run id, ...).
    wheel_names : tuple of str
        Joint names in encoder order.
    enc_t : ndarray, shape (N,)
        Encoder sample stamps in s, strictly increasing.
    ticks : ndarray, shape (N, n)
        Cumulative (unwrapped) tick counts in the counter's sign, integer-valued floats.
    ticks_per_rev : float or None
        Tick resolution if the log knows it (a reader may infer it from quantisation).
    gt_t : ndarray, shape (M,)
        Ground-truth stamps in s (M may be 0).
    gt_pose : ndarray, shape (M, 3)
        Ground-truth poses ``(x, y, theta)`` in m, m, rad, world frame.
    gyro_t : ndarray, shape (K,)
        Gyro stamps in s (K may be 0).
    gyro_z : ndarray, shape (K,)
        Yaw rate in rad/s.
    source : str
        Where it came from, for messages.
    meta : dict
        Free-form extras a reader wants to keep (OptiOdom marker indices, ...).
    """

    name: str
    wheel_names: tuple[str, ...]
    enc_t: Array
    ticks: Array
    ticks_per_rev: float | None = None
    gt_t: Array = field(default_factory=lambda: np.zeros(0))
    gt_pose: Array = field(default_factory=lambda: np.zeros((0, 3)))
    gyro_t: Array = field(default_factory=lambda: np.zeros(0))
    gyro_z: Array = field(default_factory=lambda: np.zeros(0))
    source: str = "<memory>"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        src = self.source
        for name in ("enc_t", "ticks", "gt_t", "gt_pose", "gyro_t", "gyro_z"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        object.__setattr__(self, "wheel_names", tuple(str(n) for n in self.wheel_names))
        n = len(self.wheel_names)
        if self.ticks.ndim != 2 or self.ticks.shape != (self.enc_t.shape[0], n):
            raise LogFormatError(
                f"{src}: ticks must have shape (samples, wheels) = ({self.enc_t.shape[0]}, {n}),"
                f" got {self.ticks.shape}"
            )
        if not np.all(np.isfinite(self.ticks)):
            raise LogFormatError(f"{src}: encoder ticks contain NaN or infinite values")
        _check_stamps(self.enc_t, "encoder", src)
        if self.gt_pose.shape != (self.gt_t.shape[0], 3):
            raise LogFormatError(
                f"{src}: ground-truth poses must have shape ({self.gt_t.shape[0]}, 3), "
                f"got {self.gt_pose.shape}"
            )
        if not np.all(np.isfinite(self.gt_pose)):
            raise LogFormatError(f"{src}: ground-truth poses contain NaN or infinite values")
        _check_range(self.gt_pose[:, :2], MAX_POSITION_M, "ground-truth position (m)", src)
        _check_range(self.gt_pose[:, 2], MAX_HEADING_RAD, "ground-truth heading (rad)", src)
        _check_stamps(self.gt_t, "ground-truth", src)
        if self.gyro_z.shape != self.gyro_t.shape:
            raise LogFormatError(f"{src}: gyro stamps and rates differ in length")
        if not np.all(np.isfinite(self.gyro_z)):
            raise LogFormatError(f"{src}: gyro rates contain NaN or infinite values")
        _check_range(self.gyro_z, MAX_GYRO_RADPS, "gyro rate (rad/s)", src)
        _check_stamps(self.gyro_t, "gyro", src)
        if self.ticks_per_rev is not None and not (
                self.ticks_per_rev > 0 and np.isfinite(self.ticks_per_rev)):
            raise LogFormatError(f"{src}: ticks_per_rev must be positive and finite")

    # ---------------------------------------------------------------- views
    @property
    def n_wheels(self) -> int:
        """Number of wheels n."""
        return len(self.wheel_names)

    @property
    def has_ground_truth(self) -> bool:
        """Whether the run carries ground-truth poses."""
        return self.gt_t.size > 0

    @property
    def duration(self) -> float:
        """Encoder duration in s."""
        return float(self.enc_t[-1] - self.enc_t[0]) if self.enc_t.size > 1 else 0.0

    def tick_increments(self) -> Array:
        """Ticks counted in each encoder interval, shape (N - 1, n)."""
        return np.diff(self.ticks, axis=0)

    def ticks_at(self, t: ArrayLike) -> Array:
        """Cumulative ticks linearly interpolated at stamps ``t`` (inside the encoder span).

        Parameters
        ----------
        t : array_like, shape (K,)
            Stamps in s.

        Returns
        -------
        ndarray, shape (K, n)
        """
        tq = np.asarray(t, dtype=float)
        return np.stack(
            [np.interp(tq, self.enc_t, self.ticks[:, j]) for j in range(self.n_wheels)], axis=-1
        )

    def overlap(self) -> tuple[float, float]:
        """Start and end (s) of the span that both encoders and ground truth cover.

        Returns ``(nan, nan)`` without ground truth or when the streams do not overlap.
        """
        if not self.has_ground_truth or self.enc_t.size == 0:
            return (float("nan"), float("nan"))
        lo = max(self.enc_t[0], self.gt_t[0])
        hi = min(self.enc_t[-1], self.gt_t[-1])
        return (float(lo), float(hi)) if hi > lo else (float("nan"), float("nan"))

    def select_wheels(self, names: Sequence[str]) -> RunLog:
        """The same run with its wheel columns reordered to ``names``.

        Raises
        ------
        WheelMismatchError
            If a name is missing or the counts differ.
        """
        names = tuple(names)
        if len(names) != self.n_wheels:
            raise WheelMismatchError(
                f"{self.source}: the log has {self.n_wheels} wheels {list(self.wheel_names)}, "
                f"the robot {len(names)} {list(names)}"
            )
        missing = [n for n in names if n not in self.wheel_names]
        if missing:
            raise WheelMismatchError(
                f"{self.source}: wheel names {missing} of the robot are not in the log, which "
                f"has {list(self.wheel_names)}"
            )
        idx = [self.wheel_names.index(n) for n in names]
        return replace(self, wheel_names=names, ticks=self.ticks[:, idx])

    def between(self, start_s: float, end_s: float) -> RunLog:
        """The same run with only the samples of every stream at ``start_s <= t <= end_s``.

        Parameters
        ----------
        start_s, end_s : float
            Span in s (the run's time base).

        Returns
        -------
        RunLog
            Same name, wheels, resolution, source and meta; stamps are not shifted.
        """
        enc = (self.enc_t >= start_s) & (self.enc_t <= end_s)
        gt = (self.gt_t >= start_s) & (self.gt_t <= end_s)
        gyro = (self.gyro_t >= start_s) & (self.gyro_t <= end_s)
        return replace(self, enc_t=self.enc_t[enc], ticks=self.ticks[enc], gt_t=self.gt_t[gt],
                       gt_pose=self.gt_pose[gt], gyro_t=self.gyro_t[gyro],
                       gyro_z=self.gyro_z[gyro], meta=dict(self.meta))

    def with_ticks_per_rev(self, ticks_per_rev: float) -> RunLog:
        """A copy with a known tick resolution."""
        return replace(self, ticks_per_rev=float(ticks_per_rev))
