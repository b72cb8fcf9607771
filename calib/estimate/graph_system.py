"""The linear system of a ``graph`` step (:mod:`calib.estimate.graph`): its linearisation, the
normal equations and their banded solve, GTSAM's elimination as the reference, and the
calibration's marginal covariance.

Each run's poses form a chain (an odometry factor joins a pose to the next), so the poses' block
of the normal equations is banded (3x3 blocks, block-tridiagonal per run) and the calibration
variable is the only coupling. The normal equations are assembled in bulk from the whitened
factor rows, once per linearisation (:func:`_normal_equations`); a step
(:func:`damped_step`) factors the damped pose block by LAPACK's banded Cholesky, reduces the
system onto the calibration (Schur complement, :func:`_schur`) and back-substitutes the poses.
The calibration's marginal covariance (:func:`covariance`) is the inverse of that reduced
system, taken by ``gtsam.Marginals``, so that GTSAM judges indeterminacy (a gauge).
``LINEAR_SOLVER = "gtsam"`` builds the same system as a ``GaussianFactorGraph`` of whitened
``gtsam.JacobianFactor`` s (:func:`_gaussian_graph`) and lets GTSAM eliminate it (sequential
elimination, poses in chain order, the calibration last): the reference that
``tests/test_graph_solver.py`` holds the banded solver to.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import gtsam
import numpy as np
from scipy import linalg
from scipy.linalg import lapack

from calib.estimate.noise import NoiseModel, whiten
from calib.estimate.problem import Layout, RunData
from calib.estimate.residuals import (
    OdometryTerms,
    mocap_terms,
    odometry_terms,
    prior_weights,
    times_chart,
)
from calib.estimate.robust import robust_cost, robust_weights
from calib.types import Array, IntArray, LossName

CAL = gtsam.symbol("c", 0)
#: Poses per proxy of the calibration variable (see :func:`_gaussian_graph`).
SEGMENT = 500


def pose_key(i: int) -> int:
    """GTSAM key of the i-th pose (runs concatenated)."""
    return gtsam.symbol("x", i)


@dataclass
class Linear:
    """The whitened, robustly weighted linear system at one linearisation point.

    Each factor's rows side by side, ``[pose blocks | calibration block | rhs]``: ``odo`` (W, r,
    7 + P) for the odometry factors (start pose, end pose; r = 3, or 4 with a gyro), ``moc``
    (M, 3, 4 + P) for the mocap priors; :attr:`oa` and the other blocks are views.
    """

    odo: Array
    o_ka: IntArray
    o_kb: IntArray
    moc: Array
    cost: float
    weighted_chi2: float  # sum of IRLS weight x squared whitened norm
    chi2_run: list[float]
    chi2_total_run: list[float]  # per run: whitened chi^2 over both factor kinds
    dof_run: list[float]  # per run: informative rows minus its pose unknowns
    odo_norms: list[Array]
    moc_norms: list[Array]
    n_down: int
    n_factors: int
    n_rows: int  # residual rows that carry information (no knot priors, no empty gyro rows)
    # (P,) scale of the calibration variable in the linear system: the columns of oc and mc
    # are the Jacobian's times cal_scale (unit norm), its solution is dc / cal_scale
    cal_scale: Array
    run_poses: tuple[int, ...] = ()  # pose variables of each run, in order
    normal: _Normal | None = None  # its normal equations, built once (:func:`_normal_of`)

    @property
    def oa(self) -> Array:
        """(W, r, 3) odometry block of the start pose."""
        return self.odo[:, :, 0:3]

    @property
    def ob(self) -> Array:
        """(W, r, 3) odometry block of the end pose."""
        return self.odo[:, :, 3:6]

    @property
    def oc(self) -> Array:
        """(W, r, P) odometry block of the (scaled) calibration."""
        return self.odo[:, :, 6:-1]

    @property
    def orhs(self) -> Array:
        """(W, r) odometry right-hand side."""
        return self.odo[:, :, -1]

    @property
    def ma(self) -> Array:
        """(M, 3, 3) mocap prior block of the pose."""
        return self.moc[:, :, 0:3]

    @property
    def mc(self) -> Array:
        """(M, 3, P) mocap prior block of the (scaled) calibration."""
        return self.moc[:, :, 3:-1]

    @property
    def mrhs(self) -> Array:
        """(M, 3) mocap prior right-hand side."""
        return self.moc[:, :, -1]


def _robust(norm: Array, k: float, loss: LossName) -> tuple[Array, float, float, int]:
    """Row scale sqrt(w) (shape (W, 1, 1)), robust cost, weighted chi^2 and outlier count."""
    w = robust_weights(norm, k, loss)
    return (np.sqrt(w)[:, None, None], robust_cost(norm, k, loss), float(np.sum(w * norm**2)),
            int(np.sum(norm > k)))


def _weigh(wm: Array, a: Array) -> Array:
    """The prior whitening ``wm`` applied to the rows ``a`` (M, 3, k): a batched product, or
    for a diagonal whitening given as its diagonal (M, 3) a row scaling (the same numbers)."""
    return wm[:, :, None] * a if wm.ndim == 2 else wm @ a


def linearize(
    runs: Sequence[RunData], layout: Layout, p: Array, poses: list[Array], beta: Array,
    noise: NoiseModel, robust_k: float, run_scale: Array, offsets: list[int],
    loss: LossName = "huber", cache: dict[int, tuple[bytes, OdometryTerms]] | None = None,
) -> Linear:
    """The whitened, robustly weighted linear system at ``(p, poses)``.

    ``cache`` (one per fit) keeps each run's odometry terms of the last linearisation: a
    re-linearisation at the same point and noise levels (a new loss phase, down-weighted runs)
    reuses them.
    """
    ka, kb = [], []
    cost, wr2, chi2, n_down, n_f, n_rows = 0.0, 0.0, [], 0, 0, 0
    # Every run's rows go straight into the stacked arrays (no concatenation afterwards).
    n_poses = sum(r.n_poses for r in runs)
    o_rows = 4 if layout.has_gyro else 3
    odo_all = np.empty((n_poses - len(runs), o_rows, 7 + layout.size))
    moc_all = np.zeros((n_poses, 3, 4 + layout.size))
    o0 = 0
    dof_run: list[float] = []
    chi2_total: list[float] = []
    odo_norms: list[Array] = []
    moc_norms: list[Array] = []
    for k, run in enumerate(runs):
        x = poses[k]
        key = p.tobytes() + x.tobytes() + repr(noise).encode()
        if cache is not None and k in cache and cache[k][0] == key:
            t = cache[k][1]
        else:
            t = odometry_terms(run, k, layout, p, x, beta, noise, 1)
            if cache is not None:
                cache[k] = (key, t)
        wl = whiten(t.cov * run_scale[k])
        # [start | end | calibration | residual], whitened in one product.
        w = t.e.shape[0]
        if o0 + w > odo_all.shape[0]:  # more windows than chained intervals: grow
            odo_all = np.concatenate([odo_all, np.empty((o0 + w - odo_all.shape[0],
                                                         *odo_all.shape[1:]))])
        rows_o = np.matmul(wl, np.concatenate([times_chart(t.ja, x[t.ia]),
                                               times_chart(t.jb, x[t.ib]), t.jp,
                                               t.e[:, :, None]], axis=2),
                           out=odo_all[o0:o0 + w])
        o0 += w
        norm = np.linalg.norm(rows_o[:, :, -1], axis=1)
        odo_norms.append(norm)
        sw, c_, w_, d_ = _robust(norm, robust_k, loss)
        cost, wr2, n_down = cost + c_, wr2 + w_, n_down + d_
        chi2_odo = float(np.sum(norm**2))
        rows_o *= sw
        rows_o[:, :, -1] *= -1.0  # the right-hand side is minus the residual
        ka.append(t.ia + offsets[k])
        kb.append(t.ib + offsets[k])
        e, jx, jm = mocap_terms(run, layout, p, x)
        # (M', 3, 3), zero at knots; without stamp jitter its diagonal (M', 3)
        wm = (prior_weights(run, noise) if noise.stamp_jitter_s else
              (1.0 / noise.mocap_sigmas())[None, :] * run.prior[:, None])
        rm = _weigh(wm, e[:, :, None])[:, :, 0]
        mnorm = np.linalg.norm(rm, axis=1)
        moc_norms.append(mnorm)
        msw, c_, w_, d_ = _robust(mnorm, robust_k, loss)
        cost, wr2, n_down = cost + c_, wr2 + w_, n_down + d_
        # The prior's whitening is a full 3x3 per pose (the stamp jitter correlates the
        # pose's components): its block rows are dense.
        m0 = offsets[k]
        rows_m = moc_all[m0:m0 + x.shape[0]]
        rows_m[:, :, 0:3] = _weigh(wm, times_chart(jx, x))
        if layout.marker:
            rows_m[:, :, 3:-1][:, :, layout.marker_slice] = _weigh(wm, jm)
        rows_m[:, :, -1] = -rm
        rows_m *= msw
        # Per run: whitened chi^2 per residual over both factor kinds.
        rows = t.n_rows + 3 * int(run.prior.sum())
        chi2_total.append(chi2_odo + float(np.sum(mnorm**2)))
        chi2.append(chi2_total[-1] / rows)
        dof_run.append(float(rows - 3 * run.n_poses))
        n_f += t.e.shape[0] + int(run.prior.sum())
        n_rows += rows
    cat = np.concatenate
    odo_all = odo_all[:o0]
    oc_all, mc_all = odo_all[:, :, 6:-1], moc_all[:, :, 3:-1]
    # The calibration variable in units of its own Jacobian column norms: lengths in metres
    # give whitened columns 1e2-1e4 times the skews' (for two poses per run, one factor
    # spanning a whole run), where GTSAM's elimination of the constrained proxy ties judges a
    # well-posed system indeterminate; scaled to unit columns it does not.
    norm = np.sqrt(np.einsum("wrp,wrp->p", oc_all, oc_all)
                   + np.einsum("mrp,mrp->p", mc_all, mc_all))
    scale = np.where(norm > 0.0, 1.0 / np.where(norm > 0.0, norm, 1.0), 1.0)
    oc_all *= scale
    mc_all *= scale
    return Linear(odo_all, cat(ka), cat(kb), moc_all, cost, wr2, chi2, chi2_total, dof_run,
                   odo_norms, moc_norms, n_down, n_f, n_rows, scale,
                   tuple(r.n_poses for r in runs))


#: Upper bandwidth of the pose block of the normal equations: each pose (3 unknowns) couples
#: only to its neighbours in its run's chain (block-tridiagonal with 3x3 blocks).
BAND = 5


@dataclass
class _Normal:
    """The normal equations ``H d = g`` of a :class:`Linear` (undamped), poses banded.

    ``H = [[H_xx, H_xc], [H_xc^T, H_cc]]`` over the pose unknowns (3 per pose, runs
    concatenated, each pose in GTSAM's local chart) and the scaled calibration. ``H_xx`` is
    block-tridiagonal along each run's chain and is held in LAPACK's upper banded storage
    (``band[BAND + i - j, j] = H_xx[i, j]``); runs do not couple (their boundary blocks are 0).
    """

    band: Array  # (BAND + 1, 3N)
    hxc: Array  # (3N, P)
    hcc: Array  # (P, P)
    gx: Array  # (3N,)
    gc: Array  # (P,)
    # per run: the calibration's own information and gradient (for the per-run scores)
    hcc_run: Array  # (R, P, P)
    gc_run: Array  # (R, P)


def _chain_factors(lin: Linear) -> bool:
    """Whether every odometry factor joins a pose to the next one, each pose starting at most
    one (the banded structure :func:`_normal_equations` relies on)."""
    ka, kb = lin.o_ka, lin.o_kb
    return bool(np.array_equal(kb, ka + 1) and np.all(np.diff(ka) > 0))


def _normal_equations(lin: Linear, run_poses: Sequence[int]) -> _Normal:
    """The undamped normal equations of ``lin`` in bulk (no loop over factors).

    Batched products of each factor's pose blocks with its rows (``[A | B]^T [A | B | C |
    rhs]``) give the poses' rows of ``H`` and ``g``; they are added along each stretch of
    chained poses (one slice per run) and the diagonal and upper blocks go to the banded
    ``H_xx``. The calibration's block is one product per run of its stacked rows.

    Parameters
    ----------
    lin : Linear
        Whitened linear system; its odometry factors chain consecutive poses
        (:func:`_chain_factors`).
    run_poses : sequence of int
        Poses of each run, in order (their sum is the number of poses ``N``).
    """
    n_poses = int(sum(run_poses))
    size = lin.odo.shape[2] - 7
    ka = lin.o_ka
    go = lin.odo[:, :, 0:6].transpose(0, 2, 1) @ lin.odo  # (W, 6, 7 + P)
    # The poses' rows of H and g: [pose block | calibration | gradient], per pose.
    hx = lin.moc[:, :, 0:3].transpose(0, 2, 1) @ lin.moc  # (N, 3, 4 + P): mocap [x | c | g]
    # Stretches of factors whose start poses are consecutive (one per run).
    cuts = np.flatnonzero(np.diff(ka) != 1) + 1
    for f0, f1 in itertools.pairwise([0, *cuts.tolist(), ka.size]):
        a0, a1 = int(ka[f0]), int(ka[f1 - 1]) + 1
        hx[a0:a1, :, 0:3] += go[f0:f1, 0:3, 0:3]
        hx[a0 + 1:a1 + 1, :, 0:3] += go[f0:f1, 3:6, 3:6]
        hx[a0:a1, :, 3:] += go[f0:f1, 0:3, 6:]
        hx[a0 + 1:a1 + 1, :, 3:] += go[f0:f1, 3:6, 6:]
    band = np.zeros((BAND + 1, 3 * n_poses))
    by_pose = band.reshape(BAND + 1, n_poses, 3)  # [row, pose k, column b of its block]
    upper = np.zeros((n_poses, 3, 3))  # H_xx[k - 1, k] = A^T B of the factor ending at k
    upper[ka + 1] = go[:, 0:3, 3:6]
    for a in range(3):
        for b in range(a, 3):  # the diagonal blocks' upper triangle
            by_pose[BAND + a - b, :, b] = hx[:, a, b]
        for b in range(3):  # the upper blocks (their band entries and the diagonal's differ)
            by_pose[BAND - 3 + a - b, :, b] = upper[:, a, b]
    # The calibration's information and gradient [H_cc | g_c] per run (both factor kinds):
    # each run's factors are contiguous (ka increases).
    ends = np.cumsum(run_poses)
    starts = ends - np.asarray(run_poses)
    o_starts, o_ends = np.searchsorted(ka, starts), np.searchsorted(ka, ends)
    cc_run = np.empty((len(run_poses), size, size + 1))
    for k, (m0, m1, o0, o1) in enumerate(zip(starts, ends, o_starts, o_ends, strict=True)):
        rows = np.concatenate([lin.odo[o0:o1, :, 6:].reshape(-1, size + 1),
                               lin.moc[m0:m1, :, 3:].reshape(-1, size + 1)])
        cc_run[k] = (rows.T @ rows)[:-1]
    cc = cc_run.sum(axis=0)
    hxc = hx[:, :, 3:-1].reshape(3 * n_poses, size)
    return _Normal(band, hxc, cc[:, :-1], hx[:, :, -1].reshape(-1), cc[:, -1],
                   cc_run[:, :, :-1], cc_run[:, :, -1])


@dataclass
class _Schur:
    """The pose block factored and the system reduced onto the calibration (Schur complement).

    With ``H_xx = U^T U`` (banded Cholesky) and ``z = U^-T [H_xc, g_x]``:
    ``s = H_cc - z_c^T z_c`` and ``r = g_c - z_c^T z_g``. ``U`` is block-diagonal over the runs,
    so are the rows of ``z``: a run's rows give its own reduced system.
    """

    chol: Array  # (BAND + 1, 3N) U in LAPACK's upper banded storage
    z: Array  # (3N, P + 1)
    s: Array  # (P, P)
    r: Array  # (P,)


def _schur(normal: _Normal, damping: float = 0.0) -> _Schur:
    """Factor the (damped) pose block and reduce the system onto the calibration.

    Marquardt damping adds ``damping * diag(H)`` to every diagonal entry (floored at ``1e-9``
    for poses and ``1e-12`` for the calibration, as the damping factors of
    :func:`_gaussian_graph`). Raises RuntimeError when the pose block is not positive definite.
    """
    band, hcc = normal.band, normal.hcc
    if damping > 0.0:
        band = band.copy()
        band[BAND] += damping * np.maximum(normal.band[BAND], 1e-9)
        hcc = hcc + np.diag(damping * np.maximum(np.diag(normal.hcc), 1e-12))
    chol, info = lapack.dpbtrf(band, lower=0)
    if info != 0:
        raise RuntimeError("Indeterminate linear system: the pose block is not positive "
                           f"definite (pivot {info})")
    z, info = lapack.dtbtrs(chol, np.column_stack([normal.hxc, normal.gx]), uplo="U",
                            trans="T")
    if info != 0:
        raise RuntimeError(f"Indeterminate linear system: the pose block is singular ({info})")
    size = hcc.shape[0]
    zc = z[:, :size]
    return _Schur(chol, z, hcc - zc.T @ zc, normal.gc - zc.T @ z[:, size])


def _solve_normal(normal: _Normal, damping: float) -> tuple[Array, Array]:
    """The damped Gauss-Newton step: ``(dc (P,), dx (N, 3))`` in the system's units.

    ``dc`` is the scaled calibration's step (times :attr:`Linear.cal_scale` gives the
    calibration's), ``dx`` each pose's in its local chart. Raises RuntimeError when the damped
    system is not positive definite.
    """
    red = _schur(normal, damping)
    size = red.s.shape[0]
    try:
        dc = linalg.cho_solve(linalg.cho_factor(red.s, check_finite=False), red.r,
                              check_finite=False)
    except linalg.LinAlgError as exc:
        raise RuntimeError(f"Indeterminate linear system: the calibration block is singular "
                           f"({exc})") from None
    dx, _ = lapack.dtbtrs(red.chol, (red.z[:, size] - red.z[:, :size] @ dc)[:, None], uplo="U")
    return dc, dx.reshape(-1, 3)


def proxy_key(j: int) -> int:
    """GTSAM key of the calibration proxy of pose segment ``j``."""
    return gtsam.symbol("s", j)


def _gaussian_graph(lin: Linear, n_poses: int, damping: float = 0.0) -> gtsam.GaussianFactorGraph:
    """The whitened linear system as a ``GaussianFactorGraph``.

    GTSAM's elimination is quadratic in the number of factors that share one variable (its
    variable index of the calibration key is rescanned at every step). So each segment of
    ``SEGMENT`` poses gets its own copy ``s_j`` of the calibration, tied to the calibration key
    by a hard (constrained) equality factor; the solution is identical and the cost linear in
    the number of poses.
    """
    unit_odo = gtsam.noiseModel.Unit.Create(lin.oa.shape[1])
    gfg = gtsam.GaussianFactorGraph()
    keys = _pose_keys(n_poses)
    add = gfg.add
    for w, (a, b) in enumerate(zip(lin.o_ka.tolist(), lin.o_kb.tolist(), strict=True)):
        add(gtsam.JacobianFactor(keys[a], lin.oa[w], keys[b], lin.ob[w],
                                 proxy_key(a // SEGMENT), lin.oc[w], lin.orhs[w], unit_odo))
    has_cal = bool(np.any(lin.mc))
    size = lin.oc.shape[2]
    tie = gtsam.noiseModel.Constrained.All(size)
    for j in range(_n_segments(n_poses)):
        add(gtsam.JacobianFactor(proxy_key(j), np.eye(size), CAL, -np.eye(size),
                                 np.zeros(size), tie))
    ma, mc, mrhs = lin.ma, lin.mc, lin.mrhs
    if damping > 0.0:
        # Marquardt damping, lambda * diag(J^T J) per variable, stacked under each pose's
        # prior rows (one factor per pose instead of two).
        dpose = np.zeros((n_poses, 3))
        np.add.at(dpose, lin.o_ka, np.sum(lin.oa**2, axis=1))
        np.add.at(dpose, lin.o_kb, np.sum(lin.ob**2, axis=1))
        dpose += np.sum(lin.ma**2, axis=1)
        d = np.sqrt(damping * np.maximum(dpose, 1e-9))
        diag = np.zeros((n_poses, 3, 3))
        diag[:, [0, 1, 2], [0, 1, 2]] = d
        ma = np.concatenate([ma, diag], axis=1)
        mc = np.concatenate([mc, np.zeros_like(mc)], axis=1)
        mrhs = np.concatenate([mrhs, np.zeros_like(mrhs)], axis=1)
        dcal = np.sum(lin.oc**2, axis=(0, 1)) + np.sum(lin.mc**2, axis=(0, 1))
        dc = np.sqrt(damping * np.maximum(dcal, 1e-12))
        add(gtsam.JacobianFactor(CAL, np.diag(dc), np.zeros(dc.size),
                                 gtsam.noiseModel.Unit.Create(dc.size)))
    unit = gtsam.noiseModel.Unit.Create(ma.shape[1])
    if has_cal:
        for i in range(n_poses):
            add(gtsam.JacobianFactor(keys[i], ma[i], proxy_key(i // SEGMENT), mc[i], mrhs[i],
                                     unit))
    else:
        for i in range(n_poses):
            add(gtsam.JacobianFactor(keys[i], ma[i], mrhs[i], unit))
    return gfg


@functools.lru_cache(maxsize=4)
def _pose_keys(n_poses: int) -> tuple[int, ...]:
    return tuple(pose_key(i) for i in range(n_poses))


def _n_segments(n_poses: int) -> int:
    return (n_poses - 1) // SEGMENT + 1


def _pose_ordering(n_poses: int) -> gtsam.Ordering:
    """Every variable but the calibration: each segment's poses in chain order, then its proxy."""
    ordering = gtsam.Ordering()
    for j in range(_n_segments(n_poses)):
        for i in range(j * SEGMENT, min((j + 1) * SEGMENT, n_poses)):
            ordering.push_back(pose_key(i))
        ordering.push_back(proxy_key(j))
    return ordering


def _calibration_covariance(gfg: gtsam.GaussianFactorGraph, n_poses: int, size: int) -> Array:
    """Marginal covariance of the calibration variable.

    The poses are eliminated along their chains first (linear cost); ``gtsam.Marginals`` of the
    remaining factor on the calibration gives its covariance. Raises RuntimeError when the
    system is indeterminant.
    """
    _, rest = gfg.eliminatePartialSequential(_pose_ordering(n_poses))
    zero = gtsam.VectorValues()
    zero.insert(CAL, np.zeros(size))
    return np.asarray(gtsam.Marginals(rest, zero).marginalCovariance(CAL))


#: The linear solver of each Levenberg-Marquardt step and of the marginals: ``"banded"`` (the
#: normal equations in bulk, each run's pose chain a banded Cholesky, the Schur complement onto
#: the calibration; ``benchmarks/bench_speed.py``) or ``"gtsam"`` (the ``GaussianFactorGraph``
#: of :func:`_gaussian_graph` and GTSAM's sequential elimination: the reference the tests hold
#: the banded solver to).
LINEAR_SOLVER: Literal["banded", "gtsam"] = "banded"


def _banded(lin: Linear) -> bool:
    """Whether ``lin`` goes to the banded solver (:data:`LINEAR_SOLVER`, chained factors)."""
    return LINEAR_SOLVER == "banded" and bool(lin.run_poses) and _chain_factors(lin)


def _normal_of(lin: Linear) -> _Normal:
    """The normal equations of ``lin``, built on first use and kept with it."""
    if lin.normal is None:
        lin.normal = _normal_equations(lin, lin.run_poses)
    return lin.normal


def damped_step(lin: Linear, n_poses: int, damping: float) -> tuple[Array, Array]:
    """The damped step of the scaled calibration (P,) and of the poses (N, 3, local chart).

    Raises RuntimeError when the damped system is indeterminant.
    """
    if _banded(lin):
        return _solve_normal(_normal_of(lin), damping)
    ordering = _pose_ordering(n_poses)
    ordering.push_back(CAL)
    delta = _gaussian_graph(lin, n_poses, damping).eliminateSequential(ordering).optimize()
    return (np.asarray(delta.at(CAL)),
            np.asarray(delta.vector(list(_pose_keys(n_poses)))).reshape(-1, 3))


def _marginal(s: Array) -> Array:
    """Inverse of the calibration's reduced information ``s`` (P, P), by ``gtsam.Marginals``.

    GTSAM's Cholesky judges whether ``s`` is indeterminant (a gauge the data cannot fix) as it
    does for the whole graph, and raises RuntimeError naming the calibration variable if so.
    """
    gfg = gtsam.GaussianFactorGraph()
    gfg.add(gtsam.HessianFactor(CAL, s, np.zeros(s.shape[0]), 0.0))
    zero = gtsam.VectorValues()
    zero.insert(CAL, np.zeros(s.shape[0]))
    return np.asarray(gtsam.Marginals(gfg, zero).marginalCovariance(CAL))


def covariance(lin: Linear, n_poses: int) -> Array:
    """Marginal covariance of the calibration at ``lin`` (no damping), shape (P, P).

    In the calibration's own units (the system's scaled variable mapped back). Raises
    RuntimeError when the system is indeterminant.
    """
    size = lin.oc.shape[2]
    if _banded(lin):
        cov = _marginal(_schur(_normal_of(lin)).s)
    else:
        cov = _calibration_covariance(_gaussian_graph(lin, n_poses, 0.0), n_poses, size)
    return cov * np.outer(lin.cal_scale, lin.cal_scale)


def run_scores_at(lin: Linear, runs: Sequence[RunData]) -> tuple[Array, Array]:
    """Per run, the calibration's information and score with that run's poses eliminated.

    Returns ``(infos (R, P, P), scores (R, P))``. At the optimum the scores sum to zero; their
    spread across runs is what the cluster covariance uses.
    """
    d = lin.cal_scale  # back from the scaled variable to the calibration's units
    if _banded(lin):
        normal = _normal_of(lin)
        red = _schur(normal)  # H_xx is block-diagonal over runs: one factorisation for all
        size = d.size
        starts = 3 * np.cumsum([0, *lin.run_poses])
        info_s, score_s = [], []
        for k, (a0, a1) in enumerate(itertools.pairwise(starts.tolist())):
            zc = red.z[a0:a1, :size]
            info_s.append(normal.hcc_run[k] - zc.T @ zc)
            score_s.append(normal.gc_run[k] - zc.T @ red.z[a0:a1, size])
        info_a, score_a = np.array(info_s), np.array(score_s)
        return info_a * np.outer(1.0 / d, 1.0 / d)[None], score_a / d[None]
    infos, scores = [], []
    o0 = m0 = 0
    for run in runs:
        m = run.n_poses
        w = m - 1
        sub = replace(lin, odo=lin.odo[o0:o0 + w], o_ka=lin.o_ka[o0:o0 + w] - m0,
                      o_kb=lin.o_kb[o0:o0 + w] - m0, moc=lin.moc[m0:m0 + m], normal=None)
        _, rest = _gaussian_graph(sub, m, 0.0).eliminatePartialSequential(_pose_ordering(m))
        a, b = gtsam.JacobianFactor(rest).jacobian()
        infos.append((a.T @ a) * np.outer(1.0 / d, 1.0 / d))
        scores.append((a.T @ b) / d)
        o0, m0 = o0 + w, m0 + m
    return np.array(infos), np.array(scores)
