"""The noise model from the calibration data itself: variance-component estimation.

At the fitted calibration ``p`` the poses of each run are re-solved (the factor graph of
:mod:`calib.estimate.residuals` with ``p`` fixed: mocap priors plus one odometry factor per mocap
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

All runs are handled as one system (their pose chains side by side, uncoupled), and the
selected inversion is odd-even cyclic reduction (:func:`_tridiagonal`): about ``log2 N`` rounds
of batched 3x3 algebra over the blocks, with closed-form 3x3 inverses
(:mod:`calib.estimate.blocks`), instead of a Python loop over the blocks.

The slip is in the estimator's parameterisation (:class:`calib.estimate.noise.NoiseModel`): the
std of relative white wheel-rate slip per ``slip_tau_s`` (1 ms) step, the simulator's and the
EKF's unit; over an interval ``dt`` the relative increment error is ``slip * sqrt(tau / dt)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from calib.errors import EstimationError
from calib.estimate.blocks import spd_inverse_soa
from calib.estimate.distributions import chi2_cdf
from calib.estimate.identifiability import natural_scale
from calib.estimate.noise import NoiseModel, residual_scale, scaled_noise
from calib.estimate.options import EstimationOptions
from calib.estimate.problem import Layout, RunData
from calib.estimate.residuals import base_poses, mocap_residuals, odometry_error, odometry_terms_at
from calib.types import Array, IntArray

__all__ = ["CLASSES", "NoiseEstimate", "estimate_noise", "next_noise"]

#: Gauss-Newton pose steps at the start levels before the first variance-component iteration
#: (the first step from the raw mocap poses is not yet at the optimum; later iterations start
#: from the previous one's poses and take one step).
WARM_UP_STEPS = 2

#: The residual classes, in the order of :attr:`NoiseEstimate.redundancy`.
CLASSES = ("slip", "wheel_walk", "mocap_position", "mocap_yaw", "stamp_jitter")

#: The stamp jitter's start level when the start model has none, s.
JITTER_START_S = 0.5e-3

#: The wheel classes (slip, walk) whose share of the wheel redundancy falls below this (5 %) are
#: set to zero and no longer estimated: a term the data do not show (the walk on a simulated
#: robot without it) would otherwise creep towards zero for many iterations.
NEGLIGIBLE_SHARE = 0.05

#: The walk's start level, when the start model has none, gives it this share of the wheel
#: variance (the rest stays with the slip).
WALK_START_SHARE = 0.5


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
        Degrees of freedom of each class (:data:`CLASSES`) at the end (0 for a class not
        estimated or found negligible).
    chi2 : dict
        Each class's chi^2 share at the end (about its redundancy when converged).
    """

    noise: NoiseModel
    iterations: int
    converged: bool
    redundancy: dict[str, float]
    chi2: dict[str, float]

    def to_section(self) -> dict[str, Any]:
        """The calibration file's ``noise`` mapping (``docs/formats.md``), ``estimated: true``."""
        return {"slip": float(self.noise.slip_sigma),
                "wheel_walk": float(self.noise.wheel_walk),
                "mocap_sigma_mm": float(self.noise.sigma_pos_m * 1e3),
                "mocap_sigma_deg": float(self.noise.sigma_yaw_deg),
                "stamp_jitter_ms": float(self.noise.stamp_jitter_s * 1e3),
                "estimated": True}


@dataclass(frozen=True)
class _RunSystem:
    """What one run contributes that does not change with the noise levels."""

    d: Array  # (W, 3) predicted relative poses at p
    cov_q: Array  # (W, 3, 3) quantisation covariance of each window
    cov_s: Array  # (W, 3, 3) slip covariance per unit slip^2
    cov_w: Array  # (W, 3, 3) walk covariance per unit walk^2 (rad^2/s)
    ia: IntArray  # (W,) start pose index (end is ia + 1)


def _run_system(run: RunData, k: int, layout: Layout, p: Array, beta: Array,
                noise: NoiseModel) -> tuple[_RunSystem, Array]:
    poses, _ = base_poses(run, layout, p)
    zero = replace(noise, slip_sigma=0.0, wheel_walk=0.0)
    t0, (c1, c2) = odometry_terms_at(run, k, layout, p, poses, beta, zero,
                                     (replace(zero, slip_sigma=1.0), replace(zero, wheel_walk=1.0)))
    if not np.array_equal(t0.ib, t0.ia + 1):
        raise EstimationError(f"run {run.name!r}: odometry windows do not chain the mocap poses")
    # e = between(X_a, X_b) - D, so D = between - e at any poses.
    rel = t0.e + 0.0
    d = odometry_error(poses[t0.ia], poses[t0.ib], np.zeros_like(rel))[0] - rel
    # The estimators' increment variances already keep only a share of the quantisation
    # (calib.estimate.noise.QUANTISATION_SHARE): their wheel-noise-free window covariance is it.
    return _RunSystem(d, t0.cov, c1 - t0.cov, c2 - t0.cov, t0.ia), poses


def _tridiagonal(diag: Array, off: Array, g: Array) -> tuple[Array, Array, Array]:
    """Solve ``N x = g`` and the tridiagonal blocks of ``N^-1`` for a block-tridiagonal ``N``.

    Odd-even cyclic reduction: the even-numbered blocks are eliminated at once (batched 3x3
    algebra), which leaves a block-tridiagonal Schur complement on the odd-numbered ones, half
    the size, solved the same way; on the way back each level's eliminated blocks get their
    solution and their blocks of the inverse (the selected inverse, as in Takahashi's
    recursion) from the level above. ``log2 M`` levels of batched products, no loop over
    blocks. ``N`` must be symmetric positive definite (every Schur complement is then too);
    a zero off-diagonal block splits the chain exactly (independent runs side by side).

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

    Raises
    ------
    numpy.linalg.LinAlgError
        When a pivot block (a Schur complement) is not positive definite: ``N`` is not.
    """
    x, sig, sig_off = _cyclic(np.ascontiguousarray(diag.transpose(1, 2, 0)),
                              np.ascontiguousarray(off.transpose(1, 2, 0)),
                              np.ascontiguousarray(g.T))
    return x.T, sig.transpose(2, 0, 1), sig_off.transpose(2, 0, 1)


# Stacks of 3x3 blocks with the block index last, (3, 3, K): a product is nine contiguous
# multiply-adds over K (numpy's matmul over (K, 3, 3) goes block by block, ten times slower).
def _mm(a: Array, b: Array) -> Array:
    return np.einsum("ijn,jkn->ikn", a, b)


def _mv(a: Array, v: Array) -> Array:
    return np.einsum("ijn,jn->in", a, v)


def _t(a: Array) -> Array:
    return a.transpose(1, 0, 2)


def _cyclic(diag: Array, off: Array, g: Array) -> tuple[Array, Array, Array]:
    """:func:`_tridiagonal` with the block index last: (3, 3, M), (3, 3, M-1), (3, M)."""
    m = diag.shape[2]
    if m == 1:
        s = spd_inverse_soa(diag)
        return _mv(s, g), s, np.empty((3, 3, 0))
    zero, z3 = np.zeros((3, 3, 1)), np.zeros((3, 1))
    cat = np.concatenate
    if m % 2 == 0:  # an odd count: every kept block has an eliminated one on either side
        diag = cat([diag, np.eye(3)[:, :, None]], axis=2)
        off, g = cat([off, zero], axis=2), cat([g, z3], axis=1)
    # Eliminated blocks e = 0, 2, ..., kept blocks j = 1, 3, ...: N[e, e+1] and N[j, j+1].
    up_e, up_j = off[:, :, 0::2], off[:, :, 1::2]
    lo_j = _t(up_e)  # N[j, j-1]
    dinv = spd_inverse_soa(diag[:, :, 0::2])
    # D_e^-1 N[e, e-1] and D_e^-1 N[e, e+1] (zero past the chain's ends), D_e^-1 g_e.
    pl = _mm(dinv, cat([zero, _t(up_j)], axis=2))
    qh = _mm(dinv, cat([up_e, zero], axis=2))
    h = _mv(dinv, g[:, 0::2])
    xk, zk, zk_off = _cyclic(
        diag[:, :, 1::2] - _mm(lo_j, qh[:, :, :-1]) - _mm(up_j, pl[:, :, 1:]),
        -_mm(up_j[:, :, :-1], qh[:, :, 1:-1]),
        g[:, 1::2] - _mv(lo_j, h[:, :-1]) - _mv(up_j, h[:, 1:]))
    xe = h - _mv(pl, cat([z3, xk], axis=1)) - _mv(qh, cat([xk, z3], axis=1))
    cross = cat([zero, zk_off, zero], axis=2)  # N^-1[e-1, e+1]
    ze_lo = -(_mm(pl, cat([zero, zk], axis=2)) + _mm(qh, _t(cross)))  # N^-1[e, e-1]
    ze_hi = -(_mm(pl, cross) + _mm(qh, cat([zk, zero], axis=2)))  # N^-1[e, e+1]
    ze = dinv - _mm(pl, _t(ze_lo)) - _mm(qh, _t(ze_hi))
    x, sig, sig_off = np.empty_like(g), np.empty_like(diag), np.empty_like(off)
    x[:, 0::2], x[:, 1::2] = xe, xk
    sig[:, :, 0::2], sig[:, :, 1::2] = ze, zk
    sig_off[:, :, 0::2], sig_off[:, :, 1::2] = ze_hi[:, :, :-1], _t(ze_lo[:, :, 1:])
    return x[:, :m], sig[:, :, :m], sig_off[:, :, : m - 1]


@dataclass(frozen=True)
class _Stack:
    """Every run's :class:`_RunSystem` and ground truth side by side, poses concatenated.

    The pose chains follow each other (run after run) without coupling, so one
    block-tridiagonal system holds all runs. The windows are indexed by the link between
    consecutive poses ``i, i+1`` (``N - 1`` of them): a link between two runs is a dummy window
    (no prediction, unit covariance) of weight zero (:attr:`link`), so every window array lines
    up with the poses by slicing, without gathers and scatters. The window covariances are
    stored block index last, (3, 3, N-1), as the algebra uses them.
    """

    d: Array  # (N-1, 3) predicted relative poses at p
    cov_q: Array  # (3, 3, N-1) quantisation covariance of each window
    cov_s: Array  # (3, 3, N-1) slip covariance per unit slip^2
    cov_w: Array  # (3, 3, N-1) walk covariance per unit walk^2 (rad^2/s)
    link: Array  # (N-1,) 1 for a window, 0 between runs
    pose_guess: Array  # (N, 3)
    stamp_basis: Array  # (N, 3, n)
    marker: Array  # (2,) marker position at p


def _stack(runs: Sequence[RunData], layout: Layout, p: Array,
           systems: Sequence[_RunSystem]) -> _Stack:
    offsets = np.cumsum([0] + [r.n_poses for r in runs])
    n = int(offsets[-1])
    ia = np.concatenate([s.ia + o for s, o in zip(systems, offsets[:-1], strict=True)])
    cat = np.concatenate

    def links(blocks: list[Array], fill: Array) -> Array:
        out = np.broadcast_to(fill, (n - 1, *fill.shape)).copy()
        out[ia] = cat(blocks)
        return out

    def soa(blocks: list[Array], fill: Array) -> Array:
        return np.ascontiguousarray(links(blocks, fill).transpose(1, 2, 0))

    eye, zero = np.eye(3), np.zeros((3, 3))
    link = np.zeros(n - 1)
    link[ia] = 1.0
    return _Stack(links([s.d for s in systems], np.zeros(3)),
                  soa([s.cov_q for s in systems], eye), soa([s.cov_s for s in systems], zero),
                  soa([s.cov_w for s in systems], zero), link,
                  cat([r.pose_guess for r in runs]), cat([r.stamp_basis for r in runs]),
                  np.asarray(layout.marker_xy(p), dtype=float))


@dataclass
class _Normal:
    """The stacked runs' pose normal equations at the current poses and levels, every stack
    of 3x3 blocks with the block index last."""

    diag: Array  # (3, 3, N)
    off: Array  # (3, 3, N-1): zero between runs
    g: Array  # (3, N)
    w: Array  # (3, 3, N-1) odometry weights V^-1 (zero between runs)
    v: Array  # (3, 3, N-1) odometry covariances
    wm: Array  # (3, 3, N) prior weights (inverse prior covariances)
    vm: Array  # (3, 3, N) prior covariances


#: The residuals and Jacobians of :func:`_residuals`.
_Residuals = tuple[Array, Array, Array, Array, Array]


def _residuals(st: _Stack, x: Array) -> _Residuals:
    """Odometry and prior residuals ``(3, N-1)``, ``(3, N)`` and their Jacobians with respect
    to the start, end and prior pose, ``(3, 3, N-1)``, ``(3, 3, N)``, block index last."""
    e, ja, jb = odometry_error(x[:-1], x[1:], st.d)
    em, jx, _ = mocap_residuals(st.pose_guess, st.marker, x)

    def soa(a: Array) -> Array:
        return np.ascontiguousarray(np.moveaxis(a, 0, -1))

    return soa(e), soa(ja), soa(jb), soa(em), soa(jx)


def _normal(st: _Stack, poses: Array, noise: NoiseModel,
            res: _Residuals | None = None) -> _Normal:
    """The normal equations at ``poses`` (``res``: their :func:`_residuals`, if known)."""
    v = st.cov_q + noise.slip_sigma**2 * st.cov_s + noise.wheel_walk**2 * st.cov_w
    w = spd_inverse_soa(v) * st.link
    vm = np.ascontiguousarray(noise.prior_covariance(st.stamp_basis).transpose(1, 2, 0))
    wm = spd_inverse_soa(vm)
    e, ja, jb, em, jx = _residuals(st, poses) if res is None else res
    jat_w, jbt_w = _mm(_t(ja), w), _mm(_t(jb), w)
    jxt_w = _mm(_t(jx), wm)
    diag = _mm(jxt_w, jx)
    diag[:, :, :-1] += _mm(jat_w, ja)
    diag[:, :, 1:] += _mm(jbt_w, jb)
    off = _mm(jat_w, jb)
    g = -_mv(jxt_w, em)
    g[:, :-1] -= _mv(jat_w, e)
    g[:, 1:] -= _mv(jbt_w, e)
    return _Normal(diag, off, g, w, v, wm, vm)


def _class_shares(st: _Stack, res: _Residuals, noise: NoiseModel, nrm: _Normal, sig: Array,
                  sig_off: Array, robust_k: float = np.inf) -> tuple[Array, Array]:
    """Class chi^2 and redundancies (:data:`CLASSES` order) of the runs after their step.

    ``res`` are the residuals at the poses after the step (:func:`_residuals`); ``sig``
    (3, 3, N) and ``sig_off`` (3, 3, N-1) the tridiagonal blocks of the inverse normal matrix
    (:func:`_cyclic`). With a finite ``robust_k`` a factor whose whitened norm
    exceeds it (a glitch the robust loss sets aside) adds nothing to the chi^2, and the
    redundancies are scaled by what such a truncation leaves of a chi^2 with 3 degrees of
    freedom (``P(chi2_5 <= k^2)``): the levels are those of the factors the fit keeps, not
    inflated by its outliers.
    """
    e, ja, jb, em, jx = res
    # Odometry residual covariance: V - J Sigma J^T with J = [ja jb]; the cross terms are
    # X + X^T with X = ja Sigma_ab jb^T (the links between runs have zero weight).
    cross = _mm(_mm(ja, sig_off), _t(jb))
    jsj = (_mm(_mm(ja, sig[:, :, :-1]), _t(ja)) + _mm(_mm(jb, sig[:, :, 1:]), _t(jb)) + cross
           + _t(cross))
    qee = nrm.v - jsj
    we = _mv(nrm.w, e)
    keep = np.einsum("an,an->n", e, we) <= robust_k**2
    we = we * keep[None, :]
    rmat = _mm(_mm(nrm.w, qee), nrm.w)  # the windows' diagonal blocks of W Q_ee W
    chi, red = np.zeros(len(CLASSES)), np.zeros(len(CLASSES))
    for c, (level, cov) in enumerate(((noise.slip_sigma, st.cov_s),
                                      (noise.wheel_walk, st.cov_w))):
        chi[c] = level**2 * float(np.einsum("an,abn,bn->", we, cov, we))
        red[c] = level**2 * float(np.einsum("abn,ban->", rmat, cov))
    # Priors: residual covariance Vm - jx Sigma jx^T, the classes' shares of Vm.
    qm = nrm.vm - _mm(_mm(jx, sig), _t(jx))
    wem = _mv(nrm.wm, em)
    wem = wem * (np.einsum("an,an->n", em, wem) <= robust_k**2)[None, :]
    rm = _mm(_mm(nrm.wm, qm), nrm.wm)
    sm = noise.mocap_sigmas() ** 2
    chi[2] = sm[0] * float(np.sum(wem[:2] ** 2))
    red[2] = sm[0] * float(np.sum(rm[0, 0]) + np.sum(rm[1, 1]))
    chi[3] = sm[2] * float(np.sum(wem[2] ** 2))
    red[3] = sm[2] * float(np.sum(rm[2, 2]))
    if noise.stamp_jitter_s:
        basis = st.stamp_basis  # (N, 3, n)
        j2 = noise.stamp_jitter_s**2
        chi[4] = j2 * float(np.sum(np.einsum("man,am->mn", basis, wem) ** 2))
        red[4] = j2 * float(np.einsum("man,abm,mbn->", basis, rm, basis))
    if np.isfinite(robust_k):
        red *= float(chi2_cdf(robust_k**2, 5))
    return chi, red


def _steps(st: _Stack, poses: Array, noise: NoiseModel, shares: bool = True,
           robust_k: float = np.inf, res: _Residuals | None = None,
           ) -> tuple[Array, Array, Array, _Residuals | None]:
    """One Gauss-Newton step of every run's poses (stacked, ``(N, 3)``) at ``noise``.

    Returns the new poses, the class chi^2 and redundancies after the step, summed over the
    runs (zeros when ``shares`` is off), and the residuals at the new poses (None when
    ``shares`` is off), which the next step starts from (``res``).
    """
    nrm = _normal(st, poses, noise, res)
    dx, sig, sig_off = _cyclic(nrm.diag, nrm.off, nrm.g)
    poses = poses + dx.T
    if not shares:
        return poses, np.zeros(len(CLASSES)), np.zeros(len(CLASSES)), None
    res = _residuals(st, poses)
    chi, red = _class_shares(st, res, noise, nrm, sig, sig_off, robust_k)
    return poses, chi, red, res


#: Most over-relaxation of a class's update (:func:`_relaxed_step`), and the share of the wheel
#: redundancy below which a wheel class counts as on its way out (only those are over-relaxed).
MAX_RELAXATION = 8.0
FADING_SHARE = 0.05


def _relaxed_step(lr: Array, omega: Array, last: Array) -> tuple[Array, Array]:
    """Over-relaxed multiplicative update of the log variances: ``x += omega log(chi / red)``.

    Foerstner's plain update (``omega = 1``) converges slowly where a class's ratio keeps its
    side of 1 for many iterations (a term the data do not show only shrinks geometrically). A
    class whose ratio stays on one side doubles its ``omega`` (at most
    :data:`MAX_RELAXATION`); a class whose ratio changes side goes back to 1. The fixed point,
    every class's chi^2 equal to its redundancy (the REML score equations), is the plain
    update's.

    Returns the steps of the log variances and the new ``omega``.
    """
    same = np.sign(lr) == np.sign(last)
    omega = np.where(same, np.minimum(2.0 * omega, MAX_RELAXATION), 1.0)
    return omega * lr, omega


def estimate_noise(
    runs: Sequence[RunData], layout: Layout, p: Array, beta: Array, noise: NoiseModel,
    max_iterations: int = 15, tol: float = 1e-2, walk: bool = True, jitter: bool = False,
    robust_k: float = np.inf,
) -> NoiseEstimate:
    """Estimate the wheel and mocap noise by variance components at a fitted calibration.

    Parameters
    ----------
    runs : sequence of RunData
    layout : Layout
    p : ndarray, shape (P,)
        The fitted full vector (model parameters, marker, clock offsets), held fixed.
    beta : ndarray, shape (n,)
        Nominal drive directions, rad.
    noise : NoiseModel
        Start values (positive slip and mocap levels; ``slip_tau_s`` sets the slip's time unit;
        a zero ``wheel_walk`` starts the walk at :data:`WALK_START_SHARE` of the wheel variance).
    max_iterations : int
        Most variance-component iterations.
    tol : float
        Stop when no standard deviation changes by more than this relative amount.
    walk : bool
        Estimate the additive wheel-angle random walk beside the slip (False keeps
        ``noise.wheel_walk`` fixed, the model of omnical before the walk).
    jitter : bool
        Estimate the ground-truth stamps' timing jitter beside the mocap noise (a zero level
        starts at :data:`JITTER_START_S`). Off by default, which keeps ``noise.stamp_jitter_s``
        as given: on logs without jitter its class trades with the walk and the mocap noise
        and slows the iteration down (the simulated recovery tests did not converge in 40
        iterations); on the real sessions it comes out at 1.6-3.8 ms and changes little.
    robust_k : float
        Factors whose whitened norm exceeds this are left out of the chi^2 (with the
        redundancies corrected for the truncation): the back ends pass their robust loss's
        threshold, so glitches do not inflate the levels. ``inf``: every factor counts.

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
    if min(noise.slip_sigma, noise.sigma_pos_m, noise.sigma_yaw_deg) <= 0 or \
            noise.wheel_walk < 0:
        raise EstimationError("variance components need positive start noise levels, got "
                              f"{noise}")
    if layout.has_gyro or any(r.knot_t.size for r in runs):
        raise EstimationError("variance components do not model the gyro")
    systems, poses = [], []
    for k, r in enumerate(runs):
        s, x = _run_system(r, k, layout, p, beta, noise)
        systems.append(s)
        poses.append(x)
    if walk and noise.wheel_walk == 0.0:
        tr_s = sum(float(np.trace(s.cov_s, axis1=1, axis2=2).sum()) for s in systems)
        tr_w = sum(float(np.trace(s.cov_w, axis1=1, axis2=2).sum()) for s in systems)
        share = WALK_START_SHARE / (1.0 - WALK_START_SHARE)
        noise = replace(noise, wheel_walk=noise.slip_sigma * float(np.sqrt(share * tr_s / tr_w)))
    moving = any(bool(np.any(r.stamp_basis)) for r in runs)
    if jitter and moving and noise.stamp_jitter_s == 0.0:
        noise = replace(noise, stamp_jitter_s=JITTER_START_S)
    st = _stack(runs, layout, p, systems)
    x = np.concatenate(poses)
    try:
        for _ in range(WARM_UP_STEPS):  # from the mocap poses to the optimum at the start levels
            x = _steps(st, x, noise, shares=False)[0]
    except np.linalg.LinAlgError:  # a window or pose system not positive definite
        raise EstimationError("the pose system is singular at the start noise levels") from None
    sig = np.array([noise.slip_sigma, noise.wheel_walk, noise.sigma_pos_m, noise.sigma_yaw_deg,
                    noise.stamp_jitter_s])
    active = np.array([True, walk and noise.wheel_walk > 0, True, True,
                       jitter and noise.stamp_jitter_s > 0])
    chi = red = np.zeros(len(CLASSES))
    converged = False
    it = 0
    omega, last = np.ones(len(CLASSES)), np.zeros(len(CLASSES))
    res: _Residuals | None = None  # at the current poses, once a step has computed them
    while it < max_iterations:
        it += 1
        try:
            x, chi, red, res = _steps(st, x, noise, robust_k=robust_k, res=res)
        except np.linalg.LinAlgError:
            # One class's variance has run away (its redundancy shrinks as it grows)
            # until a window's covariance is numerically singular.
            n = noise
            raise EstimationError(
                f"the noise levels diverge (slip {n.slip_sigma:.3g}, walk {n.wheel_walk:.3g} "
                f"rad/sqrt(s), mocap {n.sigma_pos_m * 1e3:.3g} mm / {n.sigma_yaw_deg:.3g} deg): "
                "the residuals do not separate the wheels' noise from the mocap's") from None
        bad = [n for n, v, a in zip(CLASSES, red, active, strict=True) if a and v <= 0.5
               and n not in (*CLASSES[:2], "stamp_jitter")]
        if bad or red[:2][active[:2]].sum() <= 0.5:
            bad = bad or ["wheel"]
            raise EstimationError(f"no redundancy to estimate the {', '.join(bad)} noise "
                                  "(log too short or that noise negligible)")
        lr = np.where(active, np.log(np.maximum(chi, 1e-300) / np.maximum(red, 1e-300)), 0.0)
        wheel_red = red[0] + red[1]
        prior_red = red[2] + red[3] + red[4]
        # Only a term on its way out (a wheel term, or the jitter) is over-relaxed: the
        # others are coupled (walk and mocap position trade against each other) and
        # over-relaxing them cycles.
        fading = np.zeros(len(CLASSES), dtype=bool)
        fading[:2] = red[:2] < FADING_SHARE * wheel_red
        fading[4] = red[4] < FADING_SHARE * prior_red
        step, omega = _relaxed_step(lr, omega, last)
        step = np.where(fading, step, lr)
        omega = np.where(fading, omega, 1.0)
        last = lr
        new = np.where(active, sig * np.exp(0.5 * step), 0.0)
        # A wheel term the data do not show is dropped (the other carries the wheels).
        for c in (0, 1):
            if active[c] and active[1 - c] and red[c] < NEGLIGIBLE_SHARE * wheel_red:
                active[c], new[c] = False, 0.0
        if active[4] and red[4] < FADING_SHARE * prior_red:
            # the jitter trades with the mocap noise; under 5 % of the priors it is dropped
            active[4], new[4] = False, 0.0
        # The wheel classes' changes count by their share of the wheel redundancy: a term
        # holding 1 % of the wheels' variance that moves by 1 % moves the model by 1e-4.
        weight = np.ones(len(CLASSES))
        weight[:2] = red[:2] / max(wheel_red, 1e-300)
        weight[4] = red[4] / max(prior_red, 1e-300)
        keep = active & (sig > 0)
        change = float(np.max(weight[keep] * np.abs(new[keep] / sig[keep] - 1.0)))
        sig = new
        noise = replace(noise, slip_sigma=float(sig[0]), wheel_walk=float(sig[1]),
                        sigma_pos_m=float(sig[2]), sigma_yaw_deg=float(sig[3]),
                        stamp_jitter_s=float(sig[4]))
        if change < tol:
            converged = True
            break
    # A class not estimated (or dropped as negligible) has neither a share nor a redundancy.
    red, chi = np.where(active, red, 0.0), np.where(active, chi, 0.0)
    return NoiseEstimate(noise, it, converged, dict(zip(CLASSES, map(float, red), strict=True)),
                         dict(zip(CLASSES, map(float, chi), strict=True)))


#: Variance-component updates of the noise settle when no level changes by more than this
#: (relative): the next update would not move the fit.
NOISE_SETTLED = 0.05


def _levels(noise: NoiseModel) -> Array:
    """The classes' levels in :data:`CLASSES` order (slip, walk, mocap m and deg, jitter s)."""
    return np.array([noise.slip_sigma, noise.wheel_walk, noise.sigma_pos_m,
                     noise.sigma_yaw_deg, noise.stamp_jitter_s])


def consistent_with(est: NoiseEstimate, configured: NoiseModel, significance: float) -> bool:
    """Whether the components agree with the configured levels within ``significance`` sigmas.

    A class's variance estimate has a relative standard deviation of about
    ``sqrt(2 / redundancy)``; a class configured at 0 (no walk, no jitter) is consistent while
    its redundancy is below ``2 significance^2`` (its estimate not distinguishable from 0) or
    below :data:`FADING_SHARE` of its group's (wheels or priors: negligible).
    On data that match the configured noise the fit then keeps the configured levels, as
    :func:`calib.estimate.noise.scaled_noise` does for one common factor.
    """
    r = est.redundancy
    group = {"slip": r["slip"] + r["wheel_walk"], "wheel_walk": r["slip"] + r["wheel_walk"]}
    prior = r["mocap_position"] + r["mocap_yaw"] + r["stamp_jitter"]
    for c, conf, lev in zip(CLASSES, _levels(configured), _levels(est.noise), strict=True):
        red = r[c]
        if red <= 0:
            continue
        if conf > 0 and abs((lev / conf) ** 2 - 1.0) > significance * np.sqrt(2.0 / red):
            return False
        # a term the configuration leaves out counts once it is significant and holds more
        # than a negligible share of its group's variance (wheels, or the priors)
        share = red / max(group.get(c, prior), 1e-300)
        if conf == 0 and red > 2.0 * significance**2 and share > FADING_SHARE:
            return False
    return True


def next_noise(runs: Sequence[RunData], layout: Layout, p: Array, beta: Array,
               noise: NoiseModel, options: EstimationOptions, norms: Array,
               dof: int, std: Array | None = None) -> NoiseModel:
    """The noise levels a back end goes on with after its first phase has settled.

    Dense mocap: the variance components at the current fit (:func:`estimate_noise`), or the
    configured levels (``options.noise``) when the components agree with them
    (:func:`consistent_with`); ``noise`` itself once no level moves by :data:`NOISE_SETTLED`.
    Pose fixes, knots or a gyro (which the components do not model), or components that
    cannot be estimated: every level scaled by one robust factor of the whitened factor norms
    (:func:`calib.estimate.noise.scaled_noise`, never below the configured levels). ``graph``
    and ``lsq`` share it, so both minimise the same objective.

    Parameters
    ----------
    runs, layout, p, beta
        The problem and the current full vector.
    noise : NoiseModel
        The levels of the current fit.
    options : EstimationOptions
        ``noise`` (the configured levels), ``robust_k`` and the solver's significance.
    norms : ndarray, shape (F,)
        Whitened norms of every factor at ``noise``.
    dof : int
        Residuals minus unknowns.
    std : ndarray, shape (P,), optional
        The fit's current standard deviations: where one exceeds a natural unit
        (:func:`calib.estimate.identifiability.natural_scale`) the data do not determine the
        calibration, and levels estimated at such a fit would only follow its drift along the
        undetermined direction: the robust factor is taken instead.
    """
    sp = options.solver
    determined = std is None or bool(np.all(np.asarray(std) <= natural_scale(layout, p)))
    if determined and not layout.has_gyro and not any(r.knot_t.size or r.fixes for r in runs):
        try:
            est = estimate_noise(runs, layout, p, beta, noise)
        except EstimationError:
            pass
        else:
            if consistent_with(est, options.noise, sp.noise_significance):
                return options.noise
            old, new = _levels(noise), _levels(est.noise)
            moved = np.abs(new - old) > NOISE_SETTLED * np.maximum(old, new)
            return est.noise if bool(np.any(moved)) else noise
    scale = residual_scale(norms, options.robust_k, dof / (3.0 * norms.size))
    return scaled_noise(noise, options.noise, scale, dof, sp.noise_significance)
