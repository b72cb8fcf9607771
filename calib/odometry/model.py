"""The odometry EKF's equations: motion, measurements, noise, gating and the consider update.

Pure functions on arrays with an optional leading batch shape ``B`` (``()`` for one filter,
``(R,)`` for R runs at once), so that the per-message filterpy path (:mod:`calib.odometry.ekf`)
and the batched path (:mod:`calib.odometry.batch`) run the same arithmetic.

State (:class:`StateLayout`): the world pose ``(x, y, theta)`` (m, m, rad), the body twist
``(vx, vy, omega)`` (m/s, m/s, rad/s), with a gyro its bias ``b`` (rad/s), and the quantisation
errors ``e_prev``, ``e_cur`` (rad, n each) of the wheel counts at the previous and the current
encoder sample: ``ns = 6 (+1) + 2n`` estimated entries. With a parameter covariance the
calibrated kinematic parameters follow as ``P`` *consider* entries (Schmidt): they are in the
covariance, their gain rows are zero, their values never change.

Motion over an encoder interval of ``dt`` (a discrete constant-velocity model): the body twist
is constant within the interval and takes a random step at its start,
``v_k = v_{k-1} + w_k`` with ``w_k ~ N(0, diag(sigma_a^2) dt)`` (``sigma_a`` the acceleration
noise density, m/s^2/sqrt(Hz) and rad/s^2/sqrt(Hz)); the pose follows the exact arc of the
interval's twist, ``pose_k = pose_{k-1} * exp(v_k dt)`` (CONVENTIONS section 1); the bias is a
random walk of density ``sigma_b`` (rad/s/sqrt(s)); the quantisation errors shift
(``e_prev <- e_cur``) and the new sample brings a fresh ``e_cur`` of variance ``q^2 / 12``
(``q = 2 pi / ticks_per_rev``: a count is off by a uniform fraction of a tick). The mean
prediction keeps ``v``, and ``F`` is the analytic Jacobian of ``pose * exp(v dt)`` (and of the
shift) at the prior state; ``Q = G Qw G^T`` with ``G = d pose_k / d v_k`` stacked over the
identity, since the step ``w_k`` moves both.

Measurements at the end of the interval: the wheel angle increments ``dphi = W(p) v_k dt + e_cur -
e_prev`` (rad, positive along the drive direction; ``W`` the wheel matrix of
:mod:`calib.kinematics`, so they measure exactly the twist that moved the pose) and, with a gyro,
its mean rate over the interval, ``omega_k + b`` (the mean of the samples' linear interpolant,
with variance ``sigma_g^2 * spacing / dt``: :mod:`calib.odometry.gyro`). The quantisation errors
are states because they telescope: an increment is off by the difference of two counts' errors, so
treating increment errors as white noise of variance ``q^2 / 6`` would make the wheel angles
random walks and overstate the pose covariance (the mean pose NEES of 30 simulated OMR IV runs
fell from 3.1 to 2.4 at 60 s and 90 s that way). The white part of an increment's variance
(:func:`wheel_variance`) is the slip: the simulator's (and the calibration's) slip is a relative
white wheel-rate slip of standard deviation ``sigma_s`` per step of ``tau`` (1 ms), i.e. each of
the ``dt / tau`` steps of the interval adds ``sigma_s`` times its own increment, so the interval's
increment ``dphi`` carries ``sigma_s^2 * dphi^2 * tau / dt`` at a constant rate (the measured
increment stands in for the true one). No measurement is an angle modulo 2 pi (wheel increments
are unwrapped rotations, the gyro a rate), so innovations are plain differences; theta is wrapped
to ``[-pi, pi)`` after every prediction and update.

Gating (:func:`gate_measurements`): measurement ``i``'s deleted residual, its value minus what
the prior and every other measurement predict for it, ``r_i = (S^-1 y)_i / (S^-1)_ii`` with
variance ``1 / (S^-1)_ii``, gives the Mahalanobis statistic ``d_i^2 = (S^-1 y)_i^2 / (S^-1)_ii``.
With the gyro a slipping wheel stands out there (the innovation against the prior alone hides it
under the twist's process noise), and so does a gyro reading the wheels contradict. Above the
chi-square(1) quantile the worst measurement is down-weighted: its variance is raised until its
statistic sits on the gate (a Huber weight).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calib import se2
from calib.types import Array, BoolArray

__all__ = [
    "BIAS",
    "POSE",
    "TWIST",
    "StateLayout",
    "compose_jacobians",
    "gate_measurements",
    "measurement_model",
    "predict_model",
    "schmidt_joseph_update",
    "wheel_variance",
]

#: Index of the pose (x, y, theta) in the state.
POSE = slice(0, 3)
#: Index of the body twist (vx, vy, omega).
TWIST = slice(3, 6)
#: Index of the gyro bias (present with a gyro).
BIAS = 6


@dataclass(frozen=True)
class StateLayout:
    """Where the entries of the filter state sit.

    Attributes
    ----------
    n_wheels : int
    gyro : bool
        Whether the gyro bias is estimated (entry :data:`BIAS`).
    n_consider : int
        Number of consider parameters at the end.
    """

    n_wheels: int
    gyro: bool
    n_consider: int = 0

    @property
    def e_prev(self) -> slice:
        """Quantisation errors of the previous sample's counts, rad."""
        start = 7 if self.gyro else 6
        return slice(start, start + self.n_wheels)

    @property
    def e_cur(self) -> slice:
        """Quantisation errors of the current sample's counts, rad."""
        start = (7 if self.gyro else 6) + self.n_wheels
        return slice(start, start + self.n_wheels)

    @property
    def n_est(self) -> int:
        """Estimated entries (everything before the consider parameters)."""
        return (7 if self.gyro else 6) + 2 * self.n_wheels

    @property
    def dim(self) -> int:
        """Length of the state."""
        return self.n_est + self.n_consider

    @property
    def n_meas(self) -> int:
        """Rows of a full measurement: the wheels, then the gyro."""
        return self.n_wheels + (1 if self.gyro else 0)


def compose_jacobians(a: ArrayLike, b: ArrayLike) -> tuple[Array, Array]:
    """Partial derivatives of :func:`calib.se2.compose` ``a * b`` with respect to a and b.

    Parameters
    ----------
    a, b : array_like, shape (..., 3)
        Poses ``(x, y, theta)``.

    Returns
    -------
    (J_a, J_b) : ndarray, shape (..., 3, 3) each
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    shape = np.broadcast_shapes(a.shape, b.shape)[:-1]
    ja = np.zeros((*shape, 3, 3))
    ja[..., 0, 0] = ja[..., 1, 1] = ja[..., 2, 2] = 1.0
    ja[..., 0, 2] = -s * b[..., 0] - c * b[..., 1]
    ja[..., 1, 2] = c * b[..., 0] - s * b[..., 1]
    jb = np.zeros((*shape, 3, 3))
    jb[..., 0, 0], jb[..., 0, 1] = c, -s
    jb[..., 1, 0], jb[..., 1, 1] = s, c
    jb[..., 2, 2] = 1.0
    return ja, jb


def predict_model(state: ArrayLike, dt: ArrayLike, layout: StateLayout, accel_var: ArrayLike,
                  bias_var_rate: float, quant_var: float) -> tuple[Array, Array, Array]:
    """Mean prediction, its Jacobian F and the process noise Q over one interval.

    Parameters
    ----------
    state : array_like, shape (..., ns)
        Estimated state (``ns = layout.n_est``).
    dt : array_like, shape (...)
        Interval length in s.
    layout : StateLayout
    accel_var : array_like, shape (3,)
        Squared acceleration noise densities of vx, vy, omega ((m/s^2)^2/Hz, (rad/s^2)^2/Hz).
    bias_var_rate : float
        Squared bias random-walk density ((rad/s)^2/s); unused without a gyro.
    quant_var : float
        Variance of a count's quantisation error, rad^2 (``q^2 / 12``).

    Returns
    -------
    state_new : ndarray, shape (..., ns)
        ``pose * exp(v dt)`` (theta wrapped), twist and bias unchanged, ``e_prev = e_cur``,
        ``e_cur = 0``.
    F : ndarray, shape (..., ns, ns)
        Analytic Jacobian of the prediction at ``state``.
    Q : ndarray, shape (..., ns, ns)
    """
    s = np.asarray(state, dtype=float)
    dt = np.asarray(dt, dtype=float)
    ns = s.shape[-1]
    ep, ec = layout.e_prev, layout.e_cur
    pose, v = s[..., POSE], s[..., TWIST]
    d = v * dt[..., None]
    inc = se2.exp(d)
    ja, jb = compose_jacobians(pose, inc)
    g = (jb @ se2.exp_jacobian(d)) * dt[..., None, None]  # d pose_k / d v_k
    out = s.copy()
    out[..., POSE] = se2.compose(pose, inc)
    out[..., ep] = s[..., ec]
    out[..., ec] = 0.0
    f = np.zeros((*s.shape, ns))
    keep = np.arange(ep.start)
    f[..., keep, keep] = 1.0
    f[..., POSE, POSE] = ja
    f[..., POSE, TWIST] = g
    f[..., np.arange(ep.start, ep.stop), np.arange(ec.start, ec.stop)] = 1.0
    qw = np.asarray(accel_var, dtype=float) * dt[..., None]  # (..., 3) twist step variances
    gq = g * qw[..., None, :]
    q = np.zeros_like(f)
    q[..., POSE, POSE] = gq @ np.swapaxes(g, -1, -2)
    q[..., POSE, TWIST] = gq
    q[..., TWIST, POSE] = np.swapaxes(gq, -1, -2)
    q[..., 3, 3], q[..., 4, 4], q[..., 5, 5] = qw[..., 0], qw[..., 1], qw[..., 2]
    if layout.gyro:
        q[..., BIAS, BIAS] = bias_var_rate * dt
    cur = np.arange(ec.start, ec.stop)
    q[..., cur, cur] = quant_var
    return out, f, q


def measurement_model(state: ArrayLike, dt: ArrayLike, layout: StateLayout, w_matrix: Array,
                      dw_dp: Array | None) -> tuple[Array, Array, Array | None]:
    """Predicted wheel increments (and gyro mean) with their Jacobians.

    Parameters
    ----------
    state : array_like, shape (..., ns)
    dt : array_like, shape (...)
        Interval length in s.
    layout : StateLayout
        With ``layout.gyro`` the gyro row ``omega + b`` is appended.
    w_matrix : ndarray, shape (n, 3) or (..., n, 3)
        Wheel matrix at the calibrated parameters (one, or one per batch entry).
    dw_dp : ndarray, shape (n, 3, P) or (..., n, 3, P), or None
        ``dW / dp`` of the consider parameters; None without them.

    Returns
    -------
    h : ndarray, shape (..., m)
        ``m = n`` (+1 with the gyro): increments in rad, then the rate in rad/s.
    H_s : ndarray, shape (..., m, ns)
        Jacobian with respect to the estimated state.
    H_p : ndarray, shape (..., m, P) or None
        Jacobian with respect to the consider parameters.
    """
    s = np.asarray(state, dtype=float)
    dt = np.asarray(dt, dtype=float)
    m = layout.n_meas
    ep, ec = layout.e_prev, layout.e_cur
    v = s[..., TWIST]
    h = np.empty((*s.shape[:-1], m))
    w = np.asarray(w_matrix, dtype=float)
    n = w.shape[-2]
    h[..., :n] = np.einsum("...ij,...j->...i", w, v) * dt[..., None] + s[..., ec] - s[..., ep]
    hs = np.zeros((*s.shape[:-1], m, s.shape[-1]))
    hs[..., :n, TWIST] = w * dt[..., None, None]
    rows = np.arange(n)
    hs[..., rows, rows + ec.start] = 1.0
    hs[..., rows, rows + ep.start] = -1.0
    if layout.gyro:
        h[..., n] = v[..., 2] + s[..., BIAS]
        hs[..., n, 5] = 1.0
        hs[..., n, BIAS] = 1.0
    hp = None
    if dw_dp is not None:
        hp = np.zeros((*s.shape[:-1], m, dw_dp.shape[-1]))
        hp[..., :n, :] = np.einsum("...ijp,...j->...ip", dw_dp, v) * dt[..., None, None]
    return h, hs, hp


def wheel_variance(dphi: ArrayLike, dt: ArrayLike, slip_sigma: float,
                   slip_tau_s: float, wheel_walk: float = 0.0) -> Array:
    """White variance of measured wheel increments: the wheel-rate slip and the wheel walk.

    Parameters
    ----------
    dphi : array_like, shape (..., n)
        Measured increments in rad.
    dt : array_like, shape (...)
        Interval length in s.
    slip_sigma : float
        Relative slip standard deviation per ``slip_tau_s``.
    slip_tau_s : float
        Time step of the white slip in s.
    wheel_walk : float
        Additive wheel-angle random walk, rad/sqrt(s) (:class:`calib.estimate.noise.NoiseModel`).

    Returns
    -------
    ndarray, shape (..., n)
        ``slip_sigma^2 * dphi^2 * min(slip_tau_s / dt, 1) + wheel_walk^2 dt`` in rad^2 (an
        interval shorter than the slip's time step sees one slip value), the estimators'
        increment variance without the quantisation (the filter carries the count errors as
        states). It may be 0 (a still wheel, no walk): the innovation covariance stays regular
        through the fresh quantisation error.
    """
    d = np.asarray(dphi, dtype=float)
    dt = np.asarray(dt, dtype=float)
    frac = np.minimum(slip_tau_s / dt, 1.0)
    out = slip_sigma**2 * d**2 * frac[..., None]
    if wheel_walk:
        out = out + wheel_walk**2 * np.broadcast_to(dt[..., None], out.shape)
    return out


def gate_measurements(y: ArrayLike, s: ArrayLike, r: ArrayLike, threshold: float, *,
                      tested: int | None = None) -> tuple[Array, Array, BoolArray, Array]:
    """Down-weight measurements whose deleted residual fails the chi-square gate.

    Passes up to ``tested`` times: each pass tests every entry not gated yet, and if the worst
    statistic ``d_i^2 = (S^-1 y)_i^2 / (S^-1)_ii`` exceeds ``threshold``, raises that entry's
    variance until its statistic equals the threshold (its deleted residual ``r_i`` and the
    variance ``s_i`` of its prediction from the rest do not depend on its own variance:
    ``R_ii' = r_i^2 / threshold - s_i``).

    With the wheels and a gyro tested together, a gyro reading that the wheels and the motion
    prior contradict is the gyro's fault (its statistic is the largest, since a gyro error moves
    the yaw rate alone), and a slipping wheel's is the wheel's: the worst statistic is the one
    whose own error explains the innovation (for one faulty entry its expected statistic is the
    largest of all).

    Parameters
    ----------
    y : array_like, shape (..., m)
        Innovations.
    s : array_like, shape (..., m, m)
        Innovation covariances with the nominal measurement noise.
    r : array_like, shape (..., m)
        Nominal measurement variances (diagonal R).
    threshold : float
        Chi-square(1) quantile.
    tested : int, optional
        Test the first ``tested`` entries only (default all ``m``).

    Returns
    -------
    r_new : ndarray, shape (..., m)
        Measurement variances after down-weighting.
    s_new : ndarray, shape (..., m, m)
        Innovation covariances with ``r_new``.
    gated : ndarray of bool, shape (..., tested)
    d2 : ndarray, shape (..., tested)
        First-pass statistics.
    """
    y = np.asarray(y, dtype=float)
    s_new = np.array(s, dtype=float)
    r_new = np.array(r, dtype=float)
    n = y.shape[-1] if tested is None else int(tested)
    gated = np.zeros((*y.shape[:-1], n), dtype=bool)
    d2_first = np.zeros((*y.shape[:-1], n))
    entries = np.arange(n)
    for k in range(n):
        si = np.linalg.inv(s_new)
        u = (si @ y[..., None])[..., 0]
        dinv = si[..., entries, entries]
        d2 = u[..., :n] ** 2 / dinv
        if k == 0:
            d2_first = d2.copy()
        cand = np.where(gated, -np.inf, d2)
        worst = np.argmax(cand, axis=-1)
        worst_d2 = np.take_along_axis(cand, worst[..., None], axis=-1)[..., 0]
        hit = worst_d2 > threshold
        if not np.any(hit):
            break
        dw = np.take_along_axis(dinv, worst[..., None], axis=-1)[..., 0]
        uw = np.take_along_axis(u, worst[..., None], axis=-1)[..., 0]
        rw = np.take_along_axis(r_new, worst[..., None], axis=-1)[..., 0]
        resid = uw / dw
        others = 1.0 / dw - rw
        inflated = np.where(hit, resid**2 / threshold - others, rw)
        add = np.where(hit, np.maximum(inflated - rw, 0.0), 0.0)
        onehot = (entries == worst[..., None]) & hit[..., None]
        r_new[..., :n] += onehot * add[..., None]
        s_new[..., entries, entries] += onehot * add[..., None]
        gated |= onehot
    return r_new, s_new, gated, d2_first


def schmidt_joseph_update(x: ArrayLike, p: ArrayLike, pht: ArrayLike, s: ArrayLike,
                          y: ArrayLike, n_est: int) -> tuple[Array, Array, Array]:
    """Kalman update in Joseph form with the consider rows of the gain set to zero.

    For any gain ``K``, ``(I - K H) P (I - K H)^T + K R K^T`` equals
    ``P - K (P H^T)^T - (P H^T) K^T + K S K^T`` with ``S = H P H^T + R``; this uses the second
    form (products with the m measurement columns only, no D x D x D products).

    Parameters
    ----------
    x : array_like, shape (..., D)
        Prior state; entries from ``n_est`` on are consider parameters.
    p : array_like, shape (..., D, D)
        Prior covariance.
    pht : array_like, shape (..., D, m)
        ``P H^T``.
    s : array_like, shape (..., m, m)
        Innovation covariance ``H P H^T + R`` (R the measurement covariance actually used).
    y : array_like, shape (..., m)
        Innovations.
    n_est : int
        Number of estimated (updated) entries.

    Returns
    -------
    x_new : ndarray, shape (..., D)
        Theta wrapped; consider entries unchanged.
    p_new : ndarray, shape (..., D, D)
        Joseph-form covariance for the consider gain, symmetrised.
    k : ndarray, shape (..., D, m)
        The gain used.
    """
    x = np.asarray(x, dtype=float)
    p = np.asarray(p, dtype=float)
    pht = np.asarray(pht, dtype=float)
    s = np.asarray(s, dtype=float)
    k = pht @ np.linalg.inv(s)
    k[..., n_est:, :] = 0.0
    x_new = x + (k @ np.asarray(y, dtype=float)[..., None])[..., 0]
    x_new[..., 2] = se2.wrap_angle(x_new[..., 2])
    kpt = k @ np.swapaxes(pht, -1, -2)
    p_new = p - kpt - np.swapaxes(kpt, -1, -2) + (k @ s) @ np.swapaxes(k, -1, -2)
    return x_new, 0.5 * (p_new + np.swapaxes(p_new, -1, -2)), k
