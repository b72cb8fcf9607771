"""The noise model the estimators assume: mocap noise, tick quantisation and wheel errors.

Each wheel angle increment has variance ``s q^2/6 + slip^2 Phi^2 (tau/dt) + walk^2 dt``:

* white multiplicative slip of standard deviation ``slip`` per correlation time ``tau`` (1 ms)
  averaged over the interval ``dt`` (the simulator's slip: one normal factor per 1 kHz step and
  wheel): an error proportional to the wheel's motion;
* an additive random walk of the wheel angle, ``walk`` in rad/sqrt(s) (``wheel_walk``): an error
  whose variance grows with time whether the wheel turns fast or slowly. Real omni wheels show
  mostly this one (roller contact, floor and carpet compliance, backlash): the error of a real
  wheel's increment against motion capture hardly depends on how far the wheel turned, and its
  accumulated variance grows linearly with the horizon (``notebooks/noise_study.ipynb``);
* a small share ``s`` (:data:`QUANTISATION_SHARE`) of the variance ``q^2/6`` of the difference
  of two floor-quantised counts (``q = 2 pi / ticks_per_rev``).

Both wheel terms are white in the increments (independent from window to window), so a chain of
odometry factors carries them exactly: the walk's increments are the walk's own.

Why only a share of ``q^2/6``. An increment's quantisation error is ``e_b - e_a``, the
difference of the count errors at its two ends, so consecutive increments share one count error
with opposite signs and their sum over any stretch of windows is again one difference: the errors
telescope instead of adding up. White noise of ``q^2/6`` per increment is right for one window
but wrong at the long time scales that fix the calibration (over 50 windows of the standard
scenario the odometry residuals at the truth vary 0.3-0.75 times what it predicts). In the chain
of odometry factors between pose variables the count error at a stamp acts as an offset of that
stamp's pose: the poses absorb it, and it joins the mocap prior's noise as ``F (q^2/12) F^T``,
2 um and 7.5 urad on OMR IV (28 000 ticks/rev), 0.4 % of the 0.5 mm / 0.1 deg mocap std,
neglected. Taken as white it made the reported std and the Cramer-Rao bound 10-16 % too large
(95 % intervals covering 98-99 %). The share kept only makes the covariance of a window in
which a wheel stands still invertible (it moves the bound by under 0.3 %).

The increment variances propagate through the forward matrix ``F`` and the arc Jacobian to a
full 3x3 covariance of each predicted window pose (:func:`window_covariance`); :func:`whiten`
turns covariances into the factors that make residuals unit-variance. The residuals themselves
are in :mod:`calib.estimate.residuals`, the robust loss applied to them in
:mod:`calib.estimate.robust`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calib.estimate.blocks import inverse_cholesky, window_sum
from calib.estimate.distributions import chi2_cdf, chi2_sf
from calib.types import Array, IntArray

__all__ = ["QUANTISATION_SHARE", "NoiseModel", "describe_noise", "increment_variances",
           "residual_scale", "scaled_noise", "whiten", "window_covariance"]

#: Share of the quantisation variance ``q^2/6`` of one increment kept as white noise (module
#: docstring): the count errors telescope along a chain of windows, this share only keeps a
#: standing wheel's window covariance regular.
QUANTISATION_SHARE = 0.01


@dataclass(frozen=True)
class NoiseModel:
    """Standard deviations the estimators assume.

    Attributes
    ----------
    sigma_pos_m : float
        Mocap position noise per axis, m.
    sigma_yaw_deg : float
        Mocap yaw noise, deg.
    slip_sigma : float
        Relative wheel slip per correlation time ``slip_tau_s`` (0.01 = 1 %).
    slip_tau_s : float
        Correlation time of the white slip, s.
    wheel_walk : float
        Additive wheel-angle random walk, rad/sqrt(s): each wheel's angle error gains
        variance ``wheel_walk^2 dt`` over ``dt`` whatever the wheel's motion (0: none, the
        model of files written before it existed).
    stamp_jitter_s : float
        Timing jitter of each wheel's reading against the ground-truth stamps, s (standard
        deviation, white from stamp to stamp and wheel to wheel): a wheel read ``d`` off the
        stamp is off by its rate times ``d`` in angle. The error grows with the speed but does
        not accumulate: it is an error of the stamp, which the pose variables take as an offset
        of its pose (:attr:`calib.estimate.problem.RunData.stamp_basis`). 0: none.
    gyro_sigma_radps : float
        White noise of a gyro sample, rad/s (used only with a gyro,
        :attr:`calib.estimate.options.EstimationOptions.gyro`).
    """

    sigma_pos_m: float = 0.5e-3
    sigma_yaw_deg: float = 0.1
    slip_sigma: float = 0.01
    slip_tau_s: float = 1e-3
    gyro_sigma_radps: float = 0.002
    wheel_walk: float = 0.0
    stamp_jitter_s: float = 0.0

    def mocap_sigmas(self) -> Array:
        """``(sigma_x, sigma_y, sigma_yaw)`` in m, m, rad, shape (3,)."""
        return np.array([self.sigma_pos_m, self.sigma_pos_m, np.radians(self.sigma_yaw_deg)])

    def prior_covariance(self, basis: Array) -> Array:
        """Covariance of each ground-truth pose, world frame, shape (M, 3, 3).

        ``diag(sigma_x^2, sigma_y^2, sigma_yaw^2) + stamp_jitter_s^2 B B^T`` with ``B`` the
        stamps' timing basis (:attr:`calib.estimate.problem.RunData.stamp_basis`, (M, 3, n)).
        """
        cov = np.broadcast_to(np.diag(self.mocap_sigmas() ** 2), (basis.shape[0], 3, 3))
        if not self.stamp_jitter_s:
            return np.array(cov)
        return cov + self.stamp_jitter_s**2 * basis @ basis.transpose(0, 2, 1)


def describe_noise(noise: NoiseModel) -> str:
    """The wheel and mocap levels in words with their units, for progress lines and reports.

    The slip reads as the relative error of a wheel's rotation over one second (its natural
    scale: ``slip sqrt(tau / 1 s)``) beside the parameter itself, the walk as the wheel-angle
    error it accumulates in one second.
    """
    per_s = noise.slip_sigma * np.sqrt(noise.slip_tau_s)
    return (f"wheel slip {noise.slip_sigma:.3g} per {noise.slip_tau_s * 1e3:g} ms step "
            f"({per_s * 100:.2g} % of a wheel's rotation over 1 s), wheel walk "
            f"{noise.wheel_walk:.3g} rad/sqrt(s) ({np.degrees(noise.wheel_walk):.2g} deg of "
            f"wheel angle in 1 s), mocap {noise.sigma_pos_m * 1e3:.3g} mm / "
            f"{noise.sigma_yaw_deg:.3g} deg, stamp jitter {noise.stamp_jitter_s * 1e3:.3g} ms")


def increment_variances(
    phi: Array, dt: Array, ticks_per_rev: float, noise: NoiseModel,
    quantisation_share: float = QUANTISATION_SHARE,
) -> Array:
    """Variance of each wheel angle increment, rad^2, shape as ``phi`` (N, n).

    ``quantisation_share * q^2/6 + slip^2 phi^2 min(tau/dt, 1) + wheel_walk^2 dt`` (module
    docstring).

    Parameters
    ----------
    phi : ndarray, shape (N, n)
        Wheel angle increments, rad.
    dt : ndarray, shape (N,)
        Duration of each increment, s.
    ticks_per_rev : float
    noise : NoiseModel
    quantisation_share : float
        Share of ``q^2/6`` taken as white (default :data:`QUANTISATION_SHARE`; 1 is the
        white-count model that ignores the telescoping).
    """
    q = 2.0 * np.pi / ticks_per_rev
    frac = np.clip(noise.slip_tau_s / np.maximum(dt, 1e-9), 0.0, 1.0)
    out = quantisation_share * q**2 / 6.0 + noise.slip_sigma**2 * phi**2 * frac[:, None]
    if noise.wheel_walk:
        out = out + noise.wheel_walk**2 * np.maximum(dt, 0.0)[:, None]
    return out


def window_covariance(
    jj: Array, fmat: Array, var_phi: Array, win: IntArray, w_count: int
) -> Array:
    """Covariance of predicted window poses from wheel angle noise, shape (W, 3, 3).

    ``Cov(D_w) = sum_j (dD/dxi_j) F diag(var_phi_j) F^T (dD/dxi_j)^T`` over the window's samples.

    Parameters
    ----------
    jj : ndarray, shape (N, 3, 3)
        ``d D_win[j] / d xi_j`` (from :func:`calib.estimate.residuals.window_prediction`).
    fmat : ndarray, shape (3, n)
        Forward matrix (twist = F w).
    var_phi : ndarray, shape (N, n)
        Wheel angle increment variances, rad^2.
    win : ndarray of int, shape (N,)
        Window of each increment.
    w_count : int
        Number of windows W.
    """
    g = (jj.reshape(-1, 3) @ fmat).reshape(jj.shape[0], 3, -1)  # (N, 3, n), one product
    return window_sum((g * var_phi[:, None, :]) @ g.transpose(0, 2, 1), win, w_count)


def whiten(cov: Array) -> Array:
    """Batched inverse Cholesky factor ``L^-1`` with ``cov = L L^T``, shape (W, 3, 3).

    Closed form for 3x3 blocks (:func:`calib.estimate.blocks.inverse_cholesky`). Raises
    ``numpy.linalg.LinAlgError`` when a block is not positive definite.
    """
    return inverse_cholesky(cov)


def residual_scale(norms: Array, k: float, share: float) -> float:
    """Robust scale of whitened 3-vector residuals: 1 when they follow the noise model.

    The M-estimate of scale with the squared norms truncated at ``k^2`` (each factor counts at
    most ``k^2``, so mocap glitches and slip bursts do not set the scale): the ``f`` with
    ``mean(min(s^2 / f^2, k^2)) = share * E[min(chi2_3, k^2 / share)]``, the expectation when
    each squared norm is ``share`` times a chi^2 with 3 degrees of freedom (``share`` = degrees
    of freedom per residual: the poses take up part of every factor's). ``k = inf`` is the
    plain ``sqrt(sum s^2 / (share * 3 * n))``.

    Parameters
    ----------
    norms : ndarray, shape (N,)
        Whitened norms of the factors (each a 3-vector).
    k : float
        Threshold of the robust loss, sigmas.
    share : float
        Degrees of freedom per residual, in (0, 1].

    Returns
    -------
    float
    """
    s2 = np.asarray(norms, dtype=float) ** 2
    if not np.isfinite(k):
        return float(np.sqrt(np.sum(s2) / (share * 3.0 * s2.size)))
    a = k * k / share
    target = share * (3.0 * chi2_cdf(a, 5) + a * chi2_sf(a, 3))
    lo, hi = -20.0, 20.0  # log f
    for _ in range(80):  # bisection: the truncated mean falls with f
        mid = 0.5 * (lo + hi)
        if np.mean(np.minimum(s2 * np.exp(-2.0 * mid), k * k)) > target:
            lo = mid
        else:
            hi = mid
    return float(np.exp(0.5 * (lo + hi)))


def scaled_noise(noise: NoiseModel, floor: NoiseModel, scale: float, dof: int,
                 significance: float = 3.0) -> NoiseModel:
    """The configured levels times the scale the residuals show, never below them.

    ``noise`` is the configured ``floor`` times one factor ``F`` (1 at the start); residuals
    whitened at ``noise`` with robust scale ``scale`` (:func:`residual_scale`) give the new
    factor ``F * scale``, applied to slip, mocap position and mocap yaw alike, so the
    configured ratios between them stay and the robust threshold is taken against the noise
    the residuals show. A new factor within ``significance`` standard deviations of
    1 (or below 1) gives the configured levels.

    The ``windowed`` back end weighs its windows this way (the graph, when its noise model
    fits, at the variance components' levels): it is the back end for runs whose errors the
    noise model does not describe (``auto`` turns to it when they scatter beyond it), where a
    weighting that does not lean on the estimated levels held up better on held-out runs of
    the real robot (``benchmarks/README.md``).

    Parameters
    ----------
    noise : NoiseModel
        The levels of the linearisation the residuals come from.
    floor : NoiseModel
        The configured levels.
    scale : float
        Robust scale of the residuals at ``noise``.
    dof : int
        Residuals minus unknowns.
    significance : float
        ``solver.noise_significance`` (:class:`calib.estimate.options.SolverParams`).

    Returns
    -------
    NoiseModel
    """
    # The factor so far, from any level the configuration does not set to 0 (slip may be).
    levels = [(getattr(noise, f), getattr(floor, f))
              for f in ("sigma_pos_m", "sigma_yaw_deg", "slip_sigma")]
    factor = next((n / f for n, f in levels if f > 0), 1.0) * scale
    if factor**2 <= 1.0 + significance * np.sqrt(2.0 / max(dof, 1)):
        return floor
    return replace(floor, slip_sigma=floor.slip_sigma * factor,
                   sigma_pos_m=floor.sigma_pos_m * factor,
                   sigma_yaw_deg=floor.sigma_yaw_deg * factor,
                   wheel_walk=floor.wheel_walk * factor,
                   stamp_jitter_s=floor.stamp_jitter_s * factor)
