"""The one residual model all back ends share: odometry between poses, mocap priors.

Notation: ``p`` is the full estimation vector: the kinematic model's parameters (see
:class:`calib.kinematics.ParamModel`), then optionally the mocap marker position ``(x_m, y_m)`` in
the base frame, then optionally one clock offset per run (s; encoder time = mocap time + offset).

*Odometry.* Between two mocap stamps the wheel angle increments ``Phi_j`` of the encoder samples
inside the interval map to body displacements ``xi_j = F(p) Phi_j`` (exact arcs,
:func:`body_increments`); composed over a window they predict the relative pose ``D(p)``
(:func:`window_prediction`). The residual of a window from pose ``X_a`` to ``X_b`` is
``e = between(X_a, X_b) - D(p)``, angle wrapped (:func:`odometry_error`); its covariance comes
from :mod:`calib.estimate.noise`.

*Mocap.* A prior per mocap pose: ``X * M - Z`` (:func:`mocap_terms`).

*Gyro.* With pose fixes and a gyro (:attr:`calib.estimate.problem.Layout.gyro`), pose variables
also sit at knots between the fixes (:attr:`calib.estimate.problem.RunData.pose_t`, no prior of
their own), and each odometry factor gets a fourth row: the heading change of its window against
the gyro's, ``e_g = (theta_b - theta_a) - (1 - c) (G - b dt)`` with ``G`` the integral of the
measured rate over the window shifted by the gyro's delay ``tau`` (``[t_a + tau, t_b + tau]`` on
the gyro's stamps: a gyro stamped ``tau`` late), ``dt`` its length, ``b`` the run's gyro bias
(rad/s) and ``c`` the gyro's scale error (``c`` and ``tau`` one for all runs; true rate =
(1 - c) (measured rate - b), so measured = (1 + c) true + b to first order; linear in ``c``,
unlike ``1 / (1 + c)``, whose pole a Levenberg-Marquardt step from a poor start can reach).
``d G / d tau`` is the rate at the window's end minus that at its start. Its variance is
the gyro's white noise integrated over the window (:class:`calib.estimate.problem.GyroData`),
independent of the wheels'. A run without a gyro, or a window the gyro does not cover, gets a
zero fourth row (zero residual and Jacobian), so every run's factors have the same rows.

:func:`odometry_terms` evaluates all windows of one run. ``graph`` and ``lsq`` use windows of one
mocap interval with the poses ``X`` as variables; ``windowed`` uses longer windows with ``X``
fixed to the mocap poses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calib import kinematics, se2
from calib.estimate.blocks import window_sum
from calib.estimate.noise import NoiseModel, increment_variances, whiten, window_covariance
from calib.estimate.problem import Layout, RunData
from calib.types import Array, IntArray


def body_increments(
    model: kinematics.ParamModel, p_model: Array, beta: Array, phi: Array
) -> tuple[Array, Array, Array]:
    """Body displacements of wheel angle increments and their Jacobian w.r.t. the model vector.

    Parameters
    ----------
    model : ParamModel
    p_model : ndarray, shape (P,)
    beta : ndarray, shape (n,)
        Nominal drive directions, rad.
    phi : ndarray, shape (N, n)
        Wheel angle increments, rad, positive along the drive direction.

    Returns
    -------
    xi : ndarray, shape (N, 3)
    dxi_dp : ndarray, shape (N, 3, P)
    fmat : ndarray, shape (3, n)
        The forward matrix ``F`` (twist = F w).
    """
    alpha, radius, arm = model.expand(p_model)
    xi, dxi_dq = kinematics.forward_kinematics_jacobian(beta, alpha, radius, arm, phi)
    fmat = kinematics.forward_matrix(kinematics.wheel_matrix(beta, alpha, radius, arm))
    n_q = dxi_dq.shape[2]
    return xi, (dxi_dq.reshape(-1, n_q) @ model.expansion).reshape(xi.shape[0], 3, -1), fmat


def window_prediction(
    xi: Array, dxi: Array, win: IntArray, w_count: int
) -> tuple[Array, Array, Array]:
    """Relative poses predicted by composing body increments over windows, with Jacobians.

    Window ``w`` composes ``exp(xi[j])`` over the increments ``j`` with ``win[j] == w``, in order.

    Parameters
    ----------
    xi : ndarray, shape (N, 3)
        Body increments.
    dxi : ndarray, shape (N, 3, P)
        Their derivatives with respect to the parameters.
    win : ndarray of int, shape (N,)
        Window of each increment: non-decreasing, every window ``0 .. w_count-1`` non-empty.
    w_count : int
        Number of windows W.

    Returns
    -------
    d : ndarray, shape (W, 3)
        Predicted relative poses ``(x, y, theta)``; theta is the unwrapped heading change.
    dd_dp : ndarray, shape (W, 3, P)
        Their derivatives with respect to the parameters.
    dd_dxi : ndarray, shape (N, 3, 3)
        ``d D_win[j] / d xi_j`` (used to propagate increment noise).
    """
    first = np.searchsorted(win, np.arange(w_count))  # index of each window's first increment
    dth = xi[:, 2]

    def window_cumsum(v: Array) -> Array:
        c = np.cumsum(v)
        base = np.concatenate([[0.0], c])[first]
        return c - base[win]  # inclusive running sum inside each window

    head = window_cumsum(dth) - dth  # heading at the start of each increment, window frame
    local, jx = se2.exp_with_jacobian(xi)
    c, s = np.cos(head), np.sin(head)
    tx = c * local[:, 0] - s * local[:, 1]
    ty = s * local[:, 0] + c * local[:, 1]
    d = np.stack(
        [np.bincount(win, w, minlength=w_count) for w in (tx, ty, dth)], axis=-1
    ).astype(np.float64)
    # d D / d xi_j: the rotated arc Jacobian, plus the heading lever S (p_end - p_after_j).
    rest_x = d[win, 0] - window_cumsum(tx)
    rest_y = d[win, 1] - window_cumsum(ty)
    # R(head) @ exp_jacobian(xi): the rotation turns the position rows (heading row kept).
    jj = np.empty_like(jx)
    cc, ss = c[:, None], s[:, None]
    jj[:, 0, :] = cc * jx[:, 0, :] - ss * jx[:, 1, :]
    jj[:, 1, :] = ss * jx[:, 0, :] + cc * jx[:, 1, :]
    jj[:, 2, :] = jx[:, 2, :]
    jj[:, 0, 2] -= rest_y
    jj[:, 1, 2] += rest_x
    return d, window_sum(jj @ dxi, win, w_count), jj



def odometry_error(
    xa: Array, xb: Array, d: Array
) -> tuple[Array, Array, Array]:
    """``e = between(xa, xb) - d`` (angle wrapped) and its partials w.r.t. ``xa`` and ``xb``.

    Parameters
    ----------
    xa, xb : ndarray, shape (W, 3)
        Window start and end poses (world).
    d : ndarray, shape (W, 3)
        Predicted relative poses.

    Returns
    -------
    e : ndarray, shape (W, 3)
    ja, jb : ndarray, shape (W, 3, 3)
        Partials with respect to the plain pose coordinates; de/dd is minus the identity.
    """
    rel = se2.between(xa, xb)
    e = rel - d
    e[:, 2] = se2.wrap_angle(e[:, 2])
    ja, jb = se2.between_jacobian(xa, xb)
    return e, ja, jb


@dataclass(frozen=True)
class OdometryTerms:
    """Window residuals of one run.

    Attributes
    ----------
    e : ndarray, shape (W, 3)
        ``between(X_a, X_b) - D(p)``.
    ja, jb : ndarray, shape (W, 3, 3)
        Partials with respect to the plain coordinates of the start and end poses.
    jp : ndarray, shape (W, 3, P)
        Partials with respect to the full estimation vector (through ``D`` and the clock).
    cov : ndarray, shape (W, 3, 3)
        Covariance of ``D`` from the wheel increment noise.
    ia, ib : ndarray of int, shape (W,)
        Pose indices (into :attr:`RunData.pose_t`) of each window's start and end pose.
    n_gyro : int
        Windows with a gyro row (the fourth row of ``e``, ``ja``, ``jb``, ``jp`` and ``cov``
        when the layout has a gyro; zero rows elsewhere).

    With a gyro in the layout every array has 4 rows instead of 3 (module docstring).
    """

    e: Array
    ja: Array
    jb: Array
    jp: Array
    cov: Array
    ia: IntArray
    ib: IntArray
    n_gyro: int = 0

    @property
    def n_rows(self) -> int:
        """Residual rows that carry information: 3 per window plus the gyro rows."""
        return 3 * self.e.shape[0] + self.n_gyro


def base_poses(run: RunData, layout: Layout, p: Array) -> tuple[Array, Array]:
    """Base poses implied by the mocap poses and the marker offset, and d/d(marker).

    The mocap body sits at ``M = (x_m, y_m, 0)`` in the base frame, so ``base = Z * M^-1``;
    at knots (:attr:`RunData.pose_t`) ``Z`` is the knot's start value.

    Returns
    -------
    poses : ndarray, shape (M', 3)
    dposes_dm : ndarray, shape (M', 3, 2)
    """
    m = layout.marker_xy(p)
    z = run.pose_guess
    c, s = np.cos(z[:, 2]), np.sin(z[:, 2])
    poses = z.copy()
    poses[:, 0] -= c * m[0] - s * m[1]
    poses[:, 1] -= s * m[0] + c * m[1]
    d = np.zeros((z.shape[0], 3, 2))
    d[:, 0, 0], d[:, 0, 1], d[:, 1, 0], d[:, 1, 1] = -c, s, -s, -c
    return poses, d


def odometry_terms(
    run: RunData, k_run: int, layout: Layout, p: Array, poses: Array, beta: Array,
    noise: NoiseModel, group: int = 1,
) -> OdometryTerms:
    """Residuals of windows of ``group`` consecutive mocap intervals of one run.

    Parameters
    ----------
    run : RunData
    k_run : int
        Index of the run (selects its clock offset).
    layout : Layout
    p : ndarray, shape (P,)
        Full estimation vector.
    poses : ndarray, shape (M, 3)
        Base poses at the run's mocap stamps (variables or mocap-derived).
    beta : ndarray, shape (n,)
        Nominal drive directions, rad.
    noise : NoiseModel
    group : int
        Mocap intervals per window (1 for ``graph`` and ``lsq``).
    """
    return odometry_terms_at(run, k_run, layout, p, poses, beta, noise, (), group)[0]


def odometry_terms_at(
    run: RunData, k_run: int, layout: Layout, p: Array, poses: Array, beta: Array,
    noise: NoiseModel, more_noise: Sequence[NoiseModel], group: int = 1,
) -> tuple[OdometryTerms, list[Array]]:
    """:func:`odometry_terms`, and the window covariances at further noise levels.

    One window prediction serves every level.

    Parameters
    ----------
    run, k_run, layout, p, poses, beta, noise, group
        As for :func:`odometry_terms`.
    more_noise : sequence of NoiseModel
        Further levels, each giving one more window covariance.

    Returns
    -------
    terms : OdometryTerms
        At ``noise``.
    covs : list of ndarray, shape (W, 3, 3)
        The covariance of the windows' predictions at each of ``more_noise`` (no gyro rows).
    """
    delta = layout.clock(p, k_run)
    g = run.grid(delta)
    xi, dxi_model, fmat = body_increments(layout.model, p[: layout.n_model], beta, g.phi)
    dxi = np.zeros((xi.shape[0], 3, layout.size))
    dxi[:, :, : layout.n_model] = dxi_model
    kc = layout.clock_index(k_run)
    if kc is not None:
        dxi[:, :, kc] = g.dphi_ddelta @ fmat.T
    win = g.win // group
    n_win = int(win[-1]) + 1
    d, dd, jj = window_prediction(xi, dxi, win, n_win)
    ia = np.arange(n_win) * group
    ib = np.minimum(ia + group, run.n_poses - 1)
    e, ja, jb = odometry_error(poses[ia], poses[ib], d)
    covs = [window_covariance(jj, fmat, increment_variances(g.phi, g.dt, run.ticks_per_rev, n),
                              win, n_win) for n in (noise, *more_noise)]
    terms = OdometryTerms(e, ja, jb, -dd, covs[0], ia, ib)
    if layout.has_gyro:
        terms = with_gyro_rows(terms, run, k_run, layout, p, poses)
    return terms, covs[1:]


def with_gyro_rows(terms: OdometryTerms, run: RunData, k_run: int, layout: Layout, p: Array,
                   poses: Array) -> OdometryTerms:
    """The odometry terms with the gyro's fourth row (module docstring).

    Parameters
    ----------
    terms : OdometryTerms
        Three-row terms of run ``k_run``.
    run : RunData
    k_run : int
    layout : Layout
        With a gyro (:attr:`Layout.has_gyro`).
    p : ndarray, shape (P,)
    poses : ndarray, shape (M', 3)
        The run's pose variables (plain coordinates).
    """
    w = terms.e.shape[0]
    t = run.pose_t
    ta, tb = t[terms.ia], t[terms.ib]
    dt = tb - ta
    ks, kd = layout.gyro_scale_index, layout.gyro_delay_index
    kb = layout.gyro_bias_index(k_run)
    ok = np.zeros(w, bool)
    eg = np.zeros(w)
    jg = np.zeros((w, layout.size))
    var = np.ones(w)
    if ks is not None and kd is not None and kb is not None and run.gyro is not None:
        tau, c, b = float(p[kd]), float(p[ks]), float(p[kb])
        ok = run.gyro.covers(ta + tau, tb + tau)
        ga, gb = ta[ok] + tau, tb[ok] + tau  # the windows on the gyro's stamps
        # Heading change the gyro measures, bias removed (scale error c not yet).
        net = run.gyro.integral(ga, gb) - b * dt[ok]
        eg[ok] = se2.wrap_angle(poses[terms.ib[ok], 2] - poses[terms.ia[ok], 2]
                                - (1.0 - c) * net)
        jg[ok, ks] = net
        jg[ok, kd] = -(1.0 - c) * (run.gyro.rate_at(gb) - run.gyro.rate_at(ga))
        jg[ok, kb] = (1.0 - c) * dt[ok]
        var[ok] = run.gyro.variance_per_s * dt[ok] * (1.0 - c) ** 2
    row = np.zeros((w, 1, 3))
    row[:, 0, 2] = ok.astype(float)
    cov = np.zeros((w, 4, 4))
    cov[:, :3, :3] = terms.cov
    cov[:, 3, 3] = var
    return OdometryTerms(
        np.concatenate([terms.e, eg[:, None]], axis=1),
        np.concatenate([terms.ja, -row], axis=1), np.concatenate([terms.jb, row], axis=1),
        np.concatenate([terms.jp, jg[:, None, :]], axis=1), cov, terms.ia, terms.ib,
        int(ok.sum()))


def mocap_terms(
    run: RunData, layout: Layout, p: Array, poses: Array
) -> tuple[Array, Array, Array]:
    """Mocap prior residuals ``X * M - Z`` (angle wrapped) with partials, at every pose variable.

    At knots (no prior, :attr:`RunData.prior`) ``Z`` is the knot's start value; the back ends
    weigh those rows by zero.

    Returns
    -------
    e : ndarray, shape (M', 3)
    jx : ndarray, shape (M', 3, 3)
        Partials with respect to the plain pose coordinates.
    jm : ndarray, shape (M', 3, 2)
        Partials with respect to the marker position.
    """
    return mocap_residuals(run.pose_guess, layout.marker_xy(p), poses)


def mocap_residuals(pose_guess: Array, marker: Array, poses: Array
                    ) -> tuple[Array, Array, Array]:
    """:func:`mocap_terms` from the ground truth ``pose_guess`` (M', 3) and the marker position
    ``marker`` (2,) directly (any poses, of one run or of several side by side)."""
    m = marker
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    pred = poses.copy()
    pred[:, 0] += c * m[0] - s * m[1]
    pred[:, 1] += s * m[0] + c * m[1]
    e = pred - pose_guess
    e[:, 2] = se2.wrap_angle(e[:, 2])
    jx = np.broadcast_to(np.eye(3), (poses.shape[0], 3, 3)).copy()
    jx[:, 0, 2] = -s * m[0] - c * m[1]
    jx[:, 1, 2] = c * m[0] - s * m[1]
    jm = np.zeros((poses.shape[0], 3, 2))
    jm[:, 0, 0], jm[:, 0, 1], jm[:, 1, 0], jm[:, 1, 1] = c, -s, s, c
    return e, jx, jm


def right_chart(poses: Array) -> Array:
    """``d plain / d local`` for GTSAM's Pose2 retraction ``X * (v)`` at ``v = 0``, (M, 3, 3)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    r = np.zeros((poses.shape[0], 3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 1, 0], r[:, 1, 1] = c, -s, s, c
    r[:, 2, 2] = 1.0
    return r


def times_chart(jac: Array, poses: Array) -> Array:
    """``jac @ right_chart(poses)``: the position columns rotated, the heading column kept.

    The product without the zeros of a batched 3x3 matrix product (the chart's heading column
    is the identity's).

    Parameters
    ----------
    jac : ndarray, shape (M, r, 3)
        Partials with respect to the plain pose coordinates.
    poses : ndarray, shape (M, 3)

    Returns
    -------
    ndarray, shape (M, r, 3)
        Partials with respect to GTSAM's local chart of each pose.
    """
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    out = np.empty(jac.shape)
    out[:, :, 0] = jac[:, :, 0] * c + jac[:, :, 1] * s
    out[:, :, 1] = jac[:, :, 1] * c - jac[:, :, 0] * s
    out[:, :, 2] = jac[:, :, 2]
    return out


def retract(poses: Array, v: Array) -> Array:
    """GTSAM's Pose2 retraction: ``X * Pose2(v_x, v_y, v_theta)`` (heading kept unwrapped)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    out = poses.copy()
    out[:, 0] += c * v[:, 0] - s * v[:, 1]
    out[:, 1] += s * v[:, 0] + c * v[:, 1]
    out[:, 2] += v[:, 2]
    return out


def prior_weights(run: RunData, noise: NoiseModel) -> Array:
    """Whitening ``L^-1`` of each pose variable's prior covariance ``L L^T``, (M', 3, 3).

    The covariance is the mocap noise plus the stamp jitter's
    (:meth:`calib.estimate.noise.NoiseModel.prior_covariance`); zero at knots (no prior).
    """
    if not noise.stamp_jitter_s:
        w = np.zeros((run.n_poses, 3, 3))
        idx = np.arange(3)
        w[:, idx, idx] = (1.0 / noise.mocap_sigmas())[None, :] * run.prior[:, None]
        return w
    return whiten(noise.prior_covariance(run.stamp_basis)) * run.prior[:, None, None]
