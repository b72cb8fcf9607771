"""The commanded motion (:class:`Trajectory`): a body twist command as a function of time, zero
before its start and after its end."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib import se2
from calib.errors import InputError

Array = NDArray[np.float64]


# --------------------------------------------------------------------------- the value
@dataclass(frozen=True, eq=False)
class Trajectory:
    """A body twist command as a function of time.

    Attributes
    ----------
    name : str
        What it is (``exciting``, ``square``, ...), for logs and reports.
    duration_s : float
        Length of the command in s; outside ``[0, duration_s]`` the twist is zero.
    fn : callable
        ``fn(t) -> twist`` for stamps ``t`` of shape (N,) inside the span, twist shape (N, 3)
        in m/s, m/s, rad/s, body frame. Use :meth:`twist` rather than calling it.
    params : mapping
        The generator's arguments and drawn values, plain numbers, for reports.
    """

    name: str
    duration_s: float
    fn: Callable[[Array], Array] = field(repr=False)
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise InputError(f"trajectory duration must be positive and finite, got "
                             f"{self.duration_s!r} s")

    def twist(self, t: ArrayLike) -> Array:
        """The commanded body twist at stamps ``t``.

        Parameters
        ----------
        t : array_like, shape (N,)
            Stamps in s (any order; values outside the span give zero).

        Returns
        -------
        ndarray, shape (N, 3)
            ``(vx, vy, omega)`` in m/s, m/s, rad/s, body frame.
        """
        tq = np.asarray(t, dtype=float)
        if tq.ndim != 1:
            raise InputError(f"trajectory stamps must have shape (N,), got {tq.shape}")
        if not np.all(np.isfinite(tq)):
            raise InputError("trajectory stamps contain NaN or infinite values")
        inside = (tq >= 0.0) & (tq <= self.duration_s)
        if inside.all():
            return np.asarray(self.fn(tq), dtype=float)
        out = np.zeros((tq.shape[0], 3))
        if np.any(inside):
            out[inside] = self.fn(tq[inside])
        return out

    def sample(self, rate_hz: float) -> tuple[Array, Array]:
        """The command on a regular grid from 0 to ``duration_s``.

        Parameters
        ----------
        rate_hz : float
            Grid rate in Hz.

        Returns
        -------
        t : ndarray, shape (N,)
            Stamps ``k / rate_hz`` in s.
        twist : ndarray, shape (N, 3)
        """
        t = time_grid(self.duration_s, rate_hz)
        return t, self.twist(t)

    def reference_path(self, rate_hz: float = 1000.0,
                       start: ArrayLike = (0.0, 0.0, 0.0)) -> tuple[Array, Array]:
        """The world path the command drives when executed exactly (midpoint twist, exact arcs).

        Parameters
        ----------
        rate_hz : float
            Integration rate in Hz.
        start : array_like, shape (3,)
            Start pose in the world frame.

        Returns
        -------
        t : ndarray, shape (N + 1,)
            ``k / rate_hz``, and ``duration_s`` last (after a shorter final step) if the
            duration is not a whole number of steps.
        pose : ndarray, shape (N + 1, 3)
        """
        t = time_grid(self.duration_s, rate_hz)
        if t[-1] < self.duration_s - 1e-12:
            t = np.append(t, self.duration_s)
        dt = np.diff(t)
        xi = self.twist(t[:-1] + 0.5 * dt) * dt[:, None]
        return t, se2.integrate(start, xi)


def time_grid(duration_s: float, rate_hz: float) -> Array:
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"rate must be positive and finite, got {rate_hz!r} Hz")
    n = math.floor(duration_s * rate_hz + 1e-9)
    return np.arange(n + 1) / float(rate_hz)


def positive(value: float, what: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{what} must be positive and finite, got {value!r}")
    return v


def zero_command(t: Array) -> Array:
    return np.zeros((np.asarray(t).shape[0], 3))
