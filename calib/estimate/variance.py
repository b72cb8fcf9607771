"""The noise model from the calibration data itself: variance-component estimation.

At the fitted calibration ``p`` the poses of each run are re-solved (the factor graph of
:mod:`calib.estimate.terms` with ``p`` fixed: mocap priors plus one odometry factor per mocap
interval, a block-tridiagonal system) and every residual class is asked to be explained by its own
variance (Foerstner's / Helmert's iteration). The classes are

* wheel slip: the slip share ``U_w = slip^2 S_w`` of each odometry window's covariance
  ``V_w = Q_w + slip^2 S_w`` (``Q_w`` from tick quantisation, known and kept),
* mocap position (x and y of every mocap prior), variance ``sigma_pos^2``,
* mocap yaw, variance ``sigma_yaw^2``.

Each iteration scales a class's variance by ``chi2_c / r_c`` with ``chi2_c = sum e^T W U_c W e``
and the redundancy ``r_c = tr(W U_c W Q_ee)`` (``W = V^-1``, ``Q_ee`` the residual covariance;
the pose blocks of the inverse normal matrix come from a selected block-tridiagonal inversion, so
the redundancies are exact for the poses; the few calibration parameters held fixed change them
by at most ``P`` out of thousands). At the fixed point every class's chi^2 equals its redundancy.

The slip is in the estimator's parameterisation (:class:`calib.estimate.noise.NoiseModel`): the
std of relative white wheel-rate slip per ``slip_tau_s`` (1 ms) step, the simulator's and the
EKF's unit; over an interval ``dt`` the relative increment error is ``slip * sqrt(tau / dt)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from calib._typing import Array, IntArray
from calib.errors import EstimationError
from calib.estimate.noise import NoiseModel
from calib.estimate.problem import Layout, RunData
from calib.estimate.terms import base_poses, mocap_terms, odometry_error, odometry_terms

__all__ = ["CLASSES", "NoiseEstimate", "estimate_noise"]

#: Gauss-Newton pose steps at the start levels before the first variance-component iteration
#: (the first step from the raw mocap poses is not yet at the optimum; later iterations start
#: from the previous one's poses and take one step).
WARM_UP_STEPS = 2

#: The residual classes, in the order of :attr:`NoiseEstimate.redundancy`.
CLASSES = ("slip", "mocap_position", "mocap_yaw")


@dataclass(frozen=True)
class NoiseEstimate:
    """Noise levels at which each residual class is explained by its own variance.

    Attributes
    ----------
    noise : NoiseModel
        The estimated model (``slip_tau_s`` kept from the start model).
    iterations : int
        Variance-component iterations run.
    converged : bool
        Whether the largest relative change of a standard deviation fell below the tolerance.
    redundancy : dict
        Degrees of freedom of each class (:data:`CLASSES`) at the end.
    chi2 : dict
        Each class's chi^2 share at the end (about its redundancy when converged).
    """

    noise: NoiseModel
    iterations: int
    converged: bool
    redundancy: dict[str, float]
    chi2: dict[str, float]

    def to_section(self) -> dict[str, Any]:
        """The calibration file's ``noise`` mapping (CONVENTIONS), ``estimated: true``."""
        return {"slip": float(self.noise.slip_sigma),
                "mocap_sigma_mm": float(self.noise.sigma_pos_m * 1e3),
                "mocap_sigma_deg": float(self.noise.sigma_yaw_deg),
                "estimated": True}


@dataclass(frozen=True)
class _RunSystem:
    """What one run contributes that does not change with the noise levels."""

    d: Array  # (W, 3) predicted relative poses at p
    cov_q: Array  # (W, 3, 3) quantisation covariance of each window
    cov_s: Array  # (W, 3, 3) slip covariance per unit slip^2
    ia: IntArray  # (W,) start pose index (end is ia + 1)


def _run_system(run: RunData, k: int, layout: Layout, p: Array, beta: Array,
                noise: NoiseModel) -> tuple[_RunSystem, Array]:
    poses, _ = base_poses(run, layout, p)
    t0 = odometry_terms(run, k, layout, p, poses, beta, replace(noise, slip_sigma=0.0))
    t1 = odometry_terms(run, k, layout, p, poses, beta, replace(noise, slip_sigma=1.0))
    if not np.array_equal(t0.ib, t0.ia + 1):
        raise EstimationError(f"run {run.name!r}: odometry windows do not chain the mocap poses")
    # e = between(X_a, X_b) - D, so D = between - e at any poses.
    rel = t0.e + 0.0
    d = odometry_error(poses[t0.ia], poses[t0.ib], np.zeros_like(rel))[0] - rel
    # The estimators' increment variances already keep only a share of the quantisation
    # (calib.estimate.noise.QUANTISATION_SHARE): their slip-free window covariance is it.
    return _RunSystem(d, t0.cov, t1.cov - t0.cov, t0.ia), poses


def _tridiagonal(diag: Array, off: Array, g: Array) -> tuple[Array, Array, Array]:
    """Solve ``N x = g`` and the tridiagonal blocks of ``N^-1`` for a block-tridiagonal ``N``.

    Parameters
    ----------
    diag : ndarray, shape (M, 3, 3)
        Diagonal blocks ``N[i, i]``.
    off : ndarray, shape (M-1, 3, 3)
        Upper blocks ``N[i, i+1]``.
    g : ndarray, shape (M, 3)

    Returns
    -------
    x : ndarray, shape (M, 3)
    sig : ndarray, shape (M, 3, 3)
        ``N^-1[i, i]``.
    sig_off : ndarray, shape (M-1, 3, 3)
        ``N^-1[i, i+1]``.
    """
    m = diag.shape[0]
    sinv = np.empty_like(diag)
    y = np.empty_like(g)
    sinv[0] = np.linalg.inv(diag[0])
    y[0] = g[0]
    for i in range(1, m):
        c = off[i - 1].T @ sinv[i - 1]
        sinv[i] = np.linalg.inv(diag[i] - c @ off[i - 1])
        y[i] = g[i] - c @ y[i - 1]
    gain = sinv[:-1] @ off  # S_i^-1 B_i
    x = np.empty_like(g)
    sig = np.empty_like(diag)
    sig_off = np.empty_like(off)
    x[-1] = sinv[-1] @ y[-1]
    sig[-1] = sinv[-1]
    for i in range(m - 2, -1, -1):
        x[i] = sinv[i] @ y[i] - gain[i] @ x[i + 1]
        sig_off[i] = -gain[i] @ sig[i + 1]
        sig[i] = sinv[i] + gain[i] @ sig[i + 1] @ gain[i].T
    return x, sig, sig_off


def _run_step(run: RunData, layout: Layout, p: Array, sys: _RunSystem, poses: Array,
              noise: NoiseModel) -> tuple[Array, Array, Array]:
    """One Gauss-Newton pose step at ``noise``; class chi^2 and redundancies after it.

    Returns
    -------
    poses : ndarray, shape (M, 3)
    chi2 : ndarray, shape (3,)
    red : ndarray, shape (3,)
    """
    s2 = noise.slip_sigma**2
    v = sys.cov_q + s2 * sys.cov_s
    w = np.linalg.inv(v)
    wm = 1.0 / noise.mocap_sigmas() ** 2
    ia, ib = sys.ia, sys.ia + 1

    def residuals(x: Array) -> tuple[Array, Array, Array, Array, Array]:
        e, ja, jb = odometry_error(x[ia], x[ib], sys.d)
        em, jx, _ = mocap_terms(run, layout, p, x)
        return e, ja, jb, em, jx

    e, ja, jb, em, jx = residuals(poses)
    jat_w, jbt_w = ja.transpose(0, 2, 1) @ w, jb.transpose(0, 2, 1) @ w
    jxt_w = jx.transpose(0, 2, 1) * wm[None, None, :]
    diag = jxt_w @ jx
    diag[ia] += jat_w @ ja
    diag[ib] += jbt_w @ jb
    off = jat_w @ jb
    g = -np.einsum("mab,mb->ma", jxt_w, em)
    g[ia] -= np.einsum("wab,wb->wa", jat_w, e)
    g[ib] -= np.einsum("wab,wb->wa", jbt_w, e)
    dx, sig, sig_off = _tridiagonal(diag, off, g)
    poses = poses + dx
    e, ja, jb, em, _ = residuals(poses)
    # Odometry residual covariance: V - J Sigma J^T with J = [ja jb].
    jsj = (ja @ sig[ia] @ ja.transpose(0, 2, 1) + jb @ sig[ib] @ jb.transpose(0, 2, 1)
           + ja @ sig_off @ jb.transpose(0, 2, 1) + jb @ sig_off.transpose(0, 2, 1)
           @ ja.transpose(0, 2, 1))
    u = s2 * sys.cov_s
    wuw = w @ u @ w
    chi_s = float(np.einsum("wa,wab,wb->", e, wuw, e))
    red_s = float(np.einsum("wab,wba->", wuw, v - jsj))
    # Mocap: W diag, residual covariance Vm - jx Sigma jx^T.
    hm = np.einsum("mab,mbc,mac->ma", jx, sig, jx) * wm[None, :]  # diag of W jx Sig jx^T
    chi_m = em**2 * wm[None, :]
    chi = np.array([chi_s, chi_m[:, :2].sum(), chi_m[:, 2].sum()])
    red = np.array([red_s, (1.0 - hm[:, :2]).sum(), (1.0 - hm[:, 2]).sum()])
    return poses, chi, red


def estimate_noise(
    runs: Sequence[RunData], layout: Layout, p: Array, beta: Array, noise: NoiseModel,
    max_iterations: int = 15, tol: float = 1e-2,
) -> NoiseEstimate:
    """Estimate slip and mocap noise by variance components at a fitted calibration.

    Parameters
    ----------
    runs : sequence of RunData
    layout : Layout
    p : ndarray, shape (P,)
        The fitted full vector (model parameters, marker, clock offsets), held fixed.
    beta : ndarray, shape (n,)
        Nominal drive directions, rad.
    noise : NoiseModel
        Start values (any positive levels; ``slip_tau_s`` sets the slip's time unit).
    max_iterations : int
        Most variance-component iterations.
    tol : float
        Stop when no standard deviation changes by more than this relative amount.

    Returns
    -------
    NoiseEstimate

    Raises
    ------
    EstimationError
        If a class has no redundancy (a run too short to tell its noise apart), the levels
        diverge until a window's covariance is singular, or the start levels are not
        positive.
    """
    if min(noise.slip_sigma, noise.sigma_pos_m, noise.sigma_yaw_deg) <= 0:
        raise EstimationError("variance components need positive start noise levels, got "
                              f"{noise}")
    if layout.has_gyro or any(r.knot_t.size for r in runs):
        raise EstimationError("variance components do not model the gyro")
    systems = []
    poses = []
    for k, r in enumerate(runs):
        s, x = _run_system(r, k, layout, p, beta, noise)
        for _ in range(WARM_UP_STEPS):  # from the mocap poses to the optimum at the start levels
            x = _run_step(r, layout, p, s, x, noise)[0]
        systems.append(s)
        poses.append(x)
    sig = np.array([noise.slip_sigma, noise.sigma_pos_m, noise.sigma_yaw_deg])
    chi = red = np.zeros(3)
    converged = False
    it = 0
    while it < max_iterations:
        it += 1
        chi, red = np.zeros(3), np.zeros(3)
        for k, (r, s) in enumerate(zip(runs, systems, strict=True)):
            try:
                poses[k], c, d = _run_step(r, layout, p, s, poses[k], noise)
            except np.linalg.LinAlgError:
                # One class's variance has run away (its redundancy shrinks as it grows)
                # until a window's covariance is numerically singular.
                n = noise
                raise EstimationError(
                    f"the noise levels diverge (slip {n.slip_sigma:.3g}, mocap "
                    f"{n.sigma_pos_m * 1e3:.3g} mm / {n.sigma_yaw_deg:.3g} deg): the residuals "
                    "do not separate slip from mocap noise") from None
            chi += c
            red += d
        if np.any(red <= 0.5):
            bad = [n for n, v in zip(CLASSES, red, strict=True) if v <= 0.5]
            raise EstimationError(f"no redundancy to estimate the {', '.join(bad)} noise "
                                  "(log too short or that noise negligible)")
        new = sig * np.sqrt(chi / red)
        change = float(np.max(np.abs(new / sig - 1.0)))
        sig = new
        noise = replace(noise, slip_sigma=float(sig[0]), sigma_pos_m=float(sig[1]),
                        sigma_yaw_deg=float(sig[2]))
        if change < tol:
            converged = True
            break
    return NoiseEstimate(noise, it, converged, dict(zip(CLASSES, map(float, red), strict=True)),
                         dict(zip(CLASSES, map(float, chi), strict=True)))
