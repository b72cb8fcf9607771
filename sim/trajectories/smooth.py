"""Smooth motions: an exciting multi-sine, a circle, a pure rotation and standing still, each a
closed-form path of a warped time that starts and ends at rest."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.errors import InputError
from sim.trajectories.base import Array, Trajectory, positive, zero_command


# --------------------------------------------------------------------------- smooth motions
@dataclass(frozen=True)
class TimeWarp:
    """A warped time ``tau(t)`` whose rate ramps 0 -> 1 over ``ramp_s`` and back at the end.

    The rate is the smoothstep ``3x^2 - 2x^3`` of ``x = t / ramp_s`` (and of the time left at the
    end), so a path ``p(tau(t))`` starts and ends at rest with continuous acceleration.
    ``tau(duration_s) = duration_s - ramp_s``.
    """

    duration_s: float
    ramp_s: float

    @classmethod
    def make(cls, duration_s: float, ramp_s: float) -> TimeWarp:
        """A warp over ``duration_s`` (ramps shortened to half the duration if needed)."""
        d = positive(duration_s, "duration_s")
        if not (math.isfinite(ramp_s) and ramp_s >= 0):
            raise InputError(f"ramp_s must be >= 0, got {ramp_s!r}")
        return cls(d, min(float(ramp_s), d / 2.0))

    @property
    def span(self) -> float:
        """``tau`` at the end, in s."""
        return self.duration_s - self.ramp_s

    def __call__(self, t: Array) -> tuple[Array, Array, Array]:
        """``tau``, ``dtau/dt`` and ``d2tau/dt2`` at ``t`` (each shape of ``t``)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration_s)
        r, d = self.ramp_s, self.duration_s
        if r == 0.0:
            return t.copy(), np.ones_like(t), np.zeros_like(t)
        tau = t - r / 2.0
        rate = np.ones_like(t)
        acc = np.zeros_like(t)
        start = t < r
        if np.any(start):
            x = t[start] / r
            tau[start] = r * (x**3 - x**4 / 2.0)
            rate[start] = 3 * x**2 - 2 * x**3
            acc[start] = 6 * x * (1 - x) / r
        end = t > d - r
        if np.any(end):
            y = (d - t[end]) / r
            tau[end] = self.span - r * (y**3 - y**4 / 2.0)
            rate[end] = 3 * y**2 - 2 * y**3
            acc[end] = -6 * y * (1 - y) / r
        return tau, rate, acc


@dataclass(frozen=True, eq=False)
class MultiSine:
    """World path ``x, y`` and heading as sums of sines of warped time (each starts at 0).

    ``q(tau) = sum_k a_k [sin(2 pi f_k tau + phi_k) - sin(phi_k)]`` for each of x (m), y (m) and
    the heading (rad), plus a constant spin ``spin_radps * tau`` on the heading.

    Attributes
    ----------
    amp, freq, phase : ndarray, shape (3, K)
        Amplitudes (m, m, rad), frequencies (Hz) and phases (rad) of x, y and heading.
    spin_radps : float
        Constant yaw rate added to the heading, rad/s.
    warp : TimeWarp
    """

    amp: Array
    freq: Array
    phase: Array
    spin_radps: float
    warp: TimeWarp

    def derivatives(self, t: Array, second: bool = True) -> tuple[Array, Array, Array | None]:
        """Value, first and (if asked) second time derivatives of ``(x, y, heading)``, (N, 3).

        The values and first derivatives keep the ``(3, K)`` sums as a short loop over K on
        (N, 3) arrays, which is several times faster than (N, 3, K) temporaries.
        """
        tau, rate, acc = self.warp(t)
        w = 2.0 * np.pi * self.freq  # (3, K)
        q = np.zeros((tau.shape[0], 3))
        dq = np.zeros_like(q)
        ddq = np.zeros_like(q) if second else None
        arg, sn, cs = np.empty_like(q), np.empty_like(q), np.empty_like(q)
        for k in range(self.freq.shape[1]):
            np.multiply.outer(tau, w[:, k], out=arg)
            arg += self.phase[:, k]
            np.sin(arg, out=sn)
            np.cos(arg, out=cs)
            if ddq is not None:
                ddq -= (self.amp[:, k] * w[:, k] ** 2) * sn
            sn *= self.amp[:, k]
            q += sn
            cs *= self.amp[:, k] * w[:, k]
            dq += cs
        q -= np.sum(self.amp * np.sin(self.phase), axis=-1)
        spin = np.array([0.0, 0.0, self.spin_radps])
        q += spin * tau[:, None]
        dq += spin
        d1 = dq * rate[:, None]
        d2 = None if ddq is None else ddq * rate[:, None] ** 2 + dq * acc[:, None]
        return q, d1, d2

    def __call__(self, t: Array) -> Array:
        q, d1, _ = self.derivatives(t, second=False)
        c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
        out = np.empty_like(d1)
        out[:, 0] = c * d1[:, 0] + s * d1[:, 1]
        out[:, 1] = c * d1[:, 1] - s * d1[:, 0]
        out[:, 2] = d1[:, 2]
        return out


def exciting(rng: np.random.Generator, duration_s: float = 60.0, max_speed_mps: float = 0.5,
             max_yaw_rate_radps: float = 1.5, max_accel_mps2: float = 2.0,
             max_extent_m: float = 1.5, spin_radps: float = 0.0,
             freq_band_hz: tuple[float, float] = (0.04, 0.2), n_sines: int = 3,
             ramp_s: float = 2.0) -> Trajectory:
    """An exciting calibration motion: multi-sine translation in all directions with rotation.

    The world path (x, y) and the heading are sums of ``n_sines`` sines each with random
    frequencies in ``freq_band_hz``, phases and weights; the heading swings over several
    radians, so the body sees translation in every direction while it turns. The amplitudes are
    then scaled so that, on a 50 Hz grid over the whole command, the speed peaks at
    ``max_speed_mps`` (less if the acceleration or extent bound binds first), the acceleration
    stays at or below ``max_accel_mps2``, the distance from the start at or below
    ``max_extent_m``, and the yaw rate peaks at ``max_yaw_rate_radps``. The defaults suit OMR IV.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws frequencies, phases and weights.
    duration_s : float
        Length in s.
    max_speed_mps, max_yaw_rate_radps, max_accel_mps2, max_extent_m : float
        Bounds: speed (m/s), yaw rate (rad/s), world acceleration (m/s^2), distance from the
        start (m).
    spin_radps : float
        A constant yaw rate on top of the heading swings (rad/s), within ``max_yaw_rate_radps``.
    freq_band_hz : (float, float)
        Band of the sine frequencies in Hz.
    n_sines : int
        Number of sines per axis.
    ramp_s : float
        Ramp from and to rest at both ends, s.

    Returns
    -------
    Trajectory
    """
    for v, what in ((max_speed_mps, "max_speed_mps"), (max_yaw_rate_radps, "max_yaw_rate_radps"),
                    (max_accel_mps2, "max_accel_mps2"), (max_extent_m, "max_extent_m")):
        positive(v, what)
    lo, hi = (float(f) for f in freq_band_hz)
    if not (0 < lo <= hi and math.isfinite(hi)):
        raise InputError(f"freq_band_hz must be (low, high) with 0 < low <= high, got "
                         f"{freq_band_hz!r}")
    if int(n_sines) != n_sines or n_sines < 1:
        raise InputError(f"n_sines must be a positive integer, got {n_sines!r}")
    if abs(spin_radps) >= max_yaw_rate_radps:
        raise InputError(f"spin_radps ({spin_radps}) must be below max_yaw_rate_radps "
                         f"({max_yaw_rate_radps})")
    warp = TimeWarp.make(duration_s, ramp_s)
    k = int(n_sines)
    freq = rng.uniform(lo, hi, size=(3, k))
    phase = rng.uniform(0.0, 2.0 * np.pi, size=(3, k))
    weight = rng.uniform(0.5, 1.0, size=(3, k)) / (2.0 * np.pi * freq)  # equal speed shares
    unit = MultiSine(weight, freq, phase, 0.0, warp)
    tg = np.linspace(0.0, warp.duration_s, max(int(warp.duration_s * 50.0), 2) + 1)
    q, d1, d2 = unit.derivatives(tg)
    assert d2 is not None
    peak_v = float(np.max(np.hypot(d1[:, 0], d1[:, 1])))
    peak_a = float(np.max(np.hypot(d2[:, 0], d2[:, 1])))
    peak_r = float(np.max(np.hypot(q[:, 0], q[:, 1])))
    peak_w = float(np.max(np.abs(d1[:, 2])))
    c_pos = min(max_speed_mps / peak_v, max_accel_mps2 / peak_a, max_extent_m / peak_r)
    # the spin adds |spin| * rate <= |spin| to the yaw rate
    c_yaw = (max_yaw_rate_radps - abs(spin_radps)) / peak_w
    amp = weight * np.array([[c_pos], [c_pos], [c_yaw]])
    fn = MultiSine(amp, freq, phase, float(spin_radps), warp)
    return Trajectory("exciting", warp.duration_s, fn, {
        "max_speed_mps": float(max_speed_mps), "max_yaw_rate_radps": float(max_yaw_rate_radps),
        "max_accel_mps2": float(max_accel_mps2), "max_extent_m": float(max_extent_m),
        "spin_radps": float(spin_radps), "ramp_s": warp.ramp_s,
        "freq_hz": freq.tolist(), "phase_rad": phase.tolist(), "amplitude": amp.tolist(),
    })


@dataclass(frozen=True, eq=False)
class _Circle:
    radius_m: float
    speed_mps: float
    sense: float  # +1 CCW, -1 CW
    tangent: bool
    warp: TimeWarp

    def __call__(self, t: Array) -> Array:
        tau, rate, _ = self.warp(t)
        s = self.speed_mps * rate
        if self.tangent:  # heading along the path: a constant body twist once ramped up
            return np.stack([s, np.zeros_like(s), self.sense * s / self.radius_m], axis=-1)
        phi = self.speed_mps * tau / self.radius_m  # angle travelled round the centre
        return np.stack([s * np.cos(phi), self.sense * s * np.sin(phi), np.zeros_like(s)],
                        axis=-1)


def circle(duration_s: float = 30.0, radius_m: float = 1.0, speed_mps: float = 0.3,
           clockwise: bool = False, heading: str = "fixed", ramp_s: float = 1.0) -> Trajectory:
    """A circle through the start, setting off forward; centred to the left (right when CW).

    Parameters
    ----------
    duration_s : float
        Length in s (laps as the speed allows).
    radius_m : float
        Radius in m.
    speed_mps : float
        Path speed in m/s.
    clockwise : bool
        Direction of travel.
    heading : {"fixed", "tangent"}
        Keep the heading fixed (the body sees the velocity turn round) or face along the path
        (a constant body twist).
    ramp_s : float
        Ramp from and to rest at both ends, s.

    Returns
    -------
    Trajectory
    """
    if heading not in ("fixed", "tangent"):
        raise InputError(f"circle heading must be 'fixed' or 'tangent', got {heading!r}")
    warp = TimeWarp.make(duration_s, ramp_s)
    r = positive(radius_m, "circle radius_m")
    v = positive(speed_mps, "circle speed_mps")
    fn = _Circle(r, v, -1.0 if clockwise else 1.0, heading == "tangent", warp)
    return Trajectory("circle", warp.duration_s, fn,
                      {"radius_m": r, "speed_mps": v, "clockwise": bool(clockwise),
                       "heading": heading, "ramp_s": warp.ramp_s})


@dataclass(frozen=True, eq=False)
class _Rotation:
    angle_rad: float
    yaw_rate: float
    accel: float
    t_acc: float
    t_cruise: float

    def __call__(self, t: Array) -> Array:
        t_end = 2 * self.t_acc + self.t_cruise
        tl = np.clip(t, 0.0, t_end)
        w = np.where(tl < self.t_acc, self.accel * tl,
                     np.where(tl > self.t_acc + self.t_cruise, self.accel * (t_end - tl),
                              self.yaw_rate))
        out = np.zeros((tl.shape[0], 3))
        out[:, 2] = math.copysign(1.0, self.angle_rad) * w
        return out


def rotation(turns: float = 2.0, yaw_rate_radps: float = 1.0,
             accel_radps2: float = 2.0) -> Trajectory:
    """Turning on the spot (a degenerate motion: it cannot separate radius from arm).

    Parameters
    ----------
    turns : float
        Full turns; negative turns clockwise.
    yaw_rate_radps : float
        Peak yaw rate in rad/s.
    accel_radps2 : float
        Yaw acceleration of the ramps in rad/s^2.

    Returns
    -------
    Trajectory
    """
    angle = 2.0 * math.pi * float(turns)
    if not math.isfinite(angle) or angle == 0.0:
        raise InputError(f"rotation turns must be finite and non-zero, got {turns!r}")
    w = positive(yaw_rate_radps, "rotation yaw_rate_radps")
    a = positive(accel_radps2, "rotation accel_radps2")
    peak = min(w, math.sqrt(abs(angle) * a))
    t_acc = peak / a
    t_cruise = max((abs(angle) - peak * t_acc) / peak, 0.0)
    fn = _Rotation(angle, peak, a, t_acc, t_cruise)
    return Trajectory("rotation", 2 * t_acc + t_cruise, fn,
                      {"turns": float(turns), "yaw_rate_radps": w, "accel_radps2": a})


def still(duration_s: float = 10.0) -> Trajectory:
    """Standing still (zero twist): for gyro bias and noise floors.

    Parameters
    ----------
    duration_s : float
        Length in s.

    Returns
    -------
    Trajectory
    """
    d = positive(duration_s, "duration_s")
    return Trajectory("still", d, zero_command, {})
