"""The ``lsq`` back end: the factor graph's objective, minimised with scipy.

:class:`Objective` is exactly the objective of :mod:`calib.estimate.graph` as a flat residual
function of the calibration and the poses at the mocap stamps (same residuals and analytic
Jacobians from :mod:`calib.estimate.residuals`, sparse). :func:`solve_lsq` eliminates the poses by
variable projection and minimises over the calibration with ``scipy.optimize.least_squares``
(:func:`least_squares_pass`, shared with :mod:`calib.estimate.windowed`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.optimize import OptimizeResult, least_squares
from scipy.sparse import csc_matrix, csr_matrix, diags
from scipy.sparse.linalg import splu

from calib.estimate.consistency import run_scales
from calib.estimate.noise import describe_noise, whiten
from calib.estimate.options import EstimationOptions
from calib.estimate.outliers import outlier_report
from calib.estimate.problem import Layout, RunData
from calib.estimate.residuals import base_poses, mocap_terms, odometry_terms, prior_weights
from calib.estimate.robust import loss_phases, robust_weights, scipy_loss
from calib.estimate.solution import Fit, Solution, finish
from calib.estimate.variance import next_noise
from calib.types import Array, LossName

__all__ = ["Objective", "least_squares_pass", "pass_limit_message", "solve_lsq"]


def least_squares_pass(
    fun: Callable[[Array], Array], jac: Callable[[Array], Any], p: Array, loss: LossName,
    options: EstimationOptions, budget: int, final: bool = True,
    n_eliminated: int | None = None,
) -> tuple[OptimizeResult, int, str]:
    """One pass of ``scipy.optimize.least_squares`` (trust region) from ``p``.

    Besides scipy's own tolerances, with ``n_eliminated`` given the pass stops (converged)
    once an accepted step moves every parameter by at most ``solver.step_tol_sigma`` of its
    standard deviation
    (``solver.start_step_factor`` times that for a pass that only starts
    the next loss phase): the Gauss-Newton std from the Jacobian at the new point with the
    robust weights, times the square root of the variance factor when that exceeds 1, as
    ``graph``'s stop test. scipy's relative tolerances alone would polish the calibration far
    below its uncertainty, one costly pose solve per trial step.

    Parameters
    ----------
    fun, jac : callable
        Whitened residuals, shape (m,), and their Jacobian, shape (m, P), at a vector; for
        variable projection the projected Jacobian (its Gauss-Newton information is the
        calibration's with the other unknowns eliminated).
    p : ndarray, shape (P,)
        Start.
    loss : {"huber", "cauchy"}
        Applied to every residual with threshold ``options.robust_k`` (plain least squares
        when that is infinite).
    options : EstimationOptions
    budget : int
        Most iterations (trial steps) this pass may take.
    final : bool
        False for a Huber phase that only starts a Cauchy one: it stops at a relative cost
        change of ``solver.start_cost_tol`` (``ftol``) instead of ``solver.scipy_tol``, as
        ``graph``'s does.
    n_eliminated : int, optional
        Unknowns eliminated from the Jacobian (the poses under variable projection), for the
        degrees of freedom of the variance factor; None for scipy's tolerances alone.

    Returns
    -------
    result : OptimizeResult
    iterations : int
        Trial steps taken: scipy evaluates the residuals once at the start and once per trial
        step.
    status : str
        ``converged``, ``max-iterations`` or ``failed``.
    """
    sp = options.solver
    tol = sp.scipy_tol
    ftol = tol if final else sp.start_cost_tol
    step_tol = sp.step_tol_sigma * (1.0 if final else sp.start_step_factor)
    k = options.robust_k
    scipy_rho, f_scale = (scipy_loss(loss), k) if np.isfinite(k) else ("linear", 1.0)
    last: dict[str, Array] = {"x": np.asarray(p, dtype=float).copy()}

    def jac_kept(x: Array) -> Any:
        j = jac(x)
        last["jac_x"], last["jac"] = np.array(x, dtype=float), j
        return j

    def stop_when_settled(intermediate_result: OptimizeResult) -> None:
        x = np.asarray(intermediate_result.x, dtype=float)
        step, last["x"] = np.abs(x - last["x"]), x.copy()
        if n_eliminated is None or "jac" not in last or not np.array_equal(last["jac_x"], x):
            return
        std = _step_std(np.asarray(last["jac"]), np.asarray(intermediate_result.fun), k, loss,
                        n_eliminated)
        if np.all(step <= step_tol * std):
            raise StopIteration

    res = least_squares(fun, p, jac=jac_kept, loss=scipy_rho, f_scale=f_scale, method="trf",
                        x_scale="jac", max_nfev=budget + 1, xtol=tol, ftol=ftol, gtol=tol,
                        callback=stop_when_settled)
    # -2: stopped by the step test above.
    status = ("converged" if res.status > 0 or res.status == -2 else
              "max-iterations" if res.status == 0 else "failed")
    return res, int(res.nfev) - 1, status


def _step_std(jac: Array, r: Array, k: float, loss: LossName, n_eliminated: int) -> Array:
    """Gauss-Newton std of the parameters, times sqrt(max(vf, 1)), shape (P,).

    ``jac`` (m, P) and the residuals ``r`` (m,) at one point; robust weights of ``loss``.
    """
    w = robust_weights(np.abs(r), k, loss)
    info = jac.T @ (w[:, None] * jac)
    vf = float(np.sum(w * r**2)) / max(r.size - jac.shape[1] - n_eliminated, 1)
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return np.full(jac.shape[1], np.inf)
    return np.sqrt(np.maximum(np.diag(cov), 0.0) * max(vf, 1.0))


def pass_limit_message(max_passes: int) -> str:
    """The message of a back end whose passes ran out before they settled."""
    return (f"pass limit reached ({max_passes} passes) before a pass in the final loss left "
            "the parameters and run weights unchanged")


class Objective:
    """The factor graph's objective as a flat residual function for scipy.

    The unknown vector is ``z = (p, poses of run 1 (M_1 x 3, plain x, y, theta), ...)``.
    Residuals are whitened odometry windows of one mocap interval, then whitened mocap priors,
    run by run. The whitening is frozen at construction (at ``p0``), so :meth:`residuals` is a
    smooth function and :meth:`jacobian` its exact derivative.
    """

    def __init__(self, runs: Sequence[RunData], layout: Layout, p0: Array, beta: Array,
                 options: EstimationOptions) -> None:
        self.runs, self.layout, self.beta, self.options = list(runs), layout, beta, options
        self.sizes = [r.n_poses for r in runs]
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)[:-1]]) * 3 + layout.size
        self.n = layout.size + 3 * int(sum(self.sizes))
        self.sig_inv = [prior_weights(r, options.noise) for r in self.runs]  # (M'_k, 3, 3) each
        self.run_scale = np.ones(len(self.runs))
        z0 = self.initial(p0)
        self.refresh(z0)
        # Residual rows that are zero by construction (knot priors, gyro rows without a gyro):
        # not counted in the degrees of freedom.
        terms = self._terms(z0, False)
        self.n_empty_rows = sum(ro.size + rm.size - n - 3 * int(r.prior.sum())
                                for (ro, rm, n), r in zip(terms, self.runs, strict=True))

    def initial(self, p0: Array) -> Array:
        """Start vector: ``p0`` and the base poses implied by the mocap."""
        return np.concatenate([p0, *[base_poses(r, self.layout, p0)[0].ravel()
                                     for r in self.runs]])

    def split(self, z: Array) -> tuple[Array, list[Array]]:
        """``(p, [poses per run])`` from the flat vector."""
        p = z[: self.layout.size]
        poses = [z[o: o + 3 * m].reshape(m, 3) for o, m in zip(self.offsets, self.sizes,
                                                               strict=True)]
        return p, poses

    def refresh(self, z: Array) -> None:
        """Recompute the odometry whitening at ``z``."""
        p, poses = self.split(z)
        self.whitening = []
        for k, run in enumerate(self.runs):
            t = odometry_terms(run, k, self.layout, p, poses[k], self.beta, self.options.noise)
            self.whitening.append(whiten(t.cov * self.run_scale[k]))

    def _terms(self, z: Array, jac: bool) -> list[tuple[Any, ...]]:
        """Per run: ``(ro, rm, n_rows)`` (whitened odometry and prior residuals, the odometry
        rows that carry information), or with ``jac`` the residuals and their Jacobian
        blocks."""
        p, poses = self.split(z)
        out: list[tuple[Any, ...]] = []
        for k, run in enumerate(self.runs):
            t = odometry_terms(run, k, self.layout, p, poses[k], self.beta, self.options.noise)
            wl = self.whitening[k]
            ro = np.einsum("wab,wb->wa", wl, t.e)
            e, jx, jm = mocap_terms(run, self.layout, p, poses[k])
            wm = self.sig_inv[k]
            rm = np.einsum("mab,mb->ma", wm, e)
            if jac:
                out.append((ro, rm, wl @ t.ja, wl @ t.jb, wl @ t.jp, t.ia, t.ib,
                            wm @ jx, wm @ jm))
            else:
                out.append((ro, rm, t.n_rows))
        return out

    def residuals(self, z: Array) -> Array:
        """Whitened residual vector."""
        return np.concatenate([np.concatenate([ro.ravel(), rm.ravel()])
                               for ro, rm, _ in self._terms(z, False)])

    def norms(self, z: Array) -> tuple[list[Array], list[Array]]:
        """Per run whitened norms of the odometry and of the mocap factors."""
        terms = self._terms(z, False)
        return ([np.linalg.norm(ro, axis=1) for ro, _, _ in terms],
                [np.linalg.norm(rm, axis=1) for _, rm, _ in terms])

    def run_chi2(self, z: Array) -> list[float]:
        """Per run mean squared whitened odometry residual per informative component."""
        return [float(np.sum(ro**2)) / max(n, 1) for ro, _, n in self._terms(z, False)]

    def run_dof_chi2(self, z: Array) -> tuple[list[float], list[float]]:
        """Per run: chi^2 per degree of freedom over both factor kinds, and the degrees of
        freedom (informative rows minus the run's pose unknowns)."""
        terms = self._terms(z, False)
        dof = [float(n + 3 * int(r.prior.sum()) - 3 * r.n_poses)
               for (_, _, n), r in zip(terms, self.runs, strict=True)]
        chi = [(float(np.sum(ro**2)) + float(np.sum(rm**2))) / max(d, 1.0)
               for (ro, rm, _), d in zip(terms, dof, strict=True)]
        return chi, dof

    def _pattern(self, blocks: list[tuple[Any, ...]]) -> tuple[Array, Array, Array]:
        rows, cols, vals = [], [], []
        r0 = 0
        lay = self.layout
        for k, (ro, rm, ja, jb, jp, ia, ib, jx, jm) in enumerate(blocks):
            w, d = ro.shape  # d = 3, or 4 with a gyro row
            base = self.offsets[k]
            rr = r0 + np.arange(w)[:, None] * d + np.arange(d)[None, :]  # (W, d)
            for jblk, idx in ((ja, ia), (jb, ib)):
                cc = base + idx[:, None] * 3 + np.arange(3)[None, :]  # (W, 3)
                rows.append(np.repeat(rr[:, :, None], 3, axis=2).ravel())
                cols.append(np.repeat(cc[:, None, :], d, axis=1).ravel())
                vals.append(jblk.ravel())
            pc = np.arange(lay.size)
            rows.append(np.repeat(rr[:, :, None], lay.size, axis=2).ravel())
            cols.append(np.broadcast_to(pc, (w, d, lay.size)).ravel())
            vals.append(jp.ravel())
            r0 += d * w
            m = rm.shape[0]
            rr = r0 + np.arange(m)[:, None] * 3 + np.arange(3)[None, :]
            cc = base + np.arange(m)[:, None] * 3 + np.arange(3)[None, :]
            rows.append(np.repeat(rr[:, :, None], 3, axis=2).ravel())
            cols.append(np.repeat(cc[:, None, :], 3, axis=1).ravel())
            vals.append(jx.ravel())
            if lay.marker:
                mc = np.arange(lay.marker_slice.start, lay.marker_slice.stop)
                rows.append(np.repeat(rr[:, :, None], 2, axis=2).ravel())
                cols.append(np.broadcast_to(mc, (m, 3, 2)).ravel())
                vals.append(jm.ravel())
            r0 += 3 * m
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)

    def jacobian(self, z: Array) -> csr_matrix:
        """Sparse analytic Jacobian (CSR), shape (residuals, len(z))."""
        blocks = self._terms(z, True)
        rows, cols, vals = self._pattern(blocks)
        m = int(sum(b[0].size + b[1].size for b in blocks))
        return csr_matrix((vals, (rows.astype(np.int64), cols.astype(np.int64))),
                          shape=(m, self.n))

    def sparsity(self, z: Array) -> csr_matrix:
        """The Jacobian's sparsity pattern (for finite differences), CSR of ones."""
        jac = self.jacobian(z)
        jac.data[:] = 1.0
        return jac


class _Projected:
    """Variable projection: the poses are solved for every calibration vector ``p``."""

    def __init__(self, obj: Objective, z0: Array, options: EstimationOptions) -> None:
        self.obj, self.k, self.solver = obj, options.robust_k, options.solver
        self.loss: LossName = "huber"
        self.n_p = obj.layout.size
        self.x = z0[self.n_p:].copy()

    def _split(self, jac: csr_matrix) -> tuple[Array, csc_matrix]:
        jc = jac.tocsc()
        return jc[:, : self.n_p].toarray(), jc[:, self.n_p:]

    def _normal(self, z: Array) -> tuple[Array, Array, csc_matrix, Any, Any]:
        """Residuals, ``J_p``, ``J_x``, the robust weights and the factorised ``J_x' W J_x``."""
        r = self.obj.residuals(z)
        jp, jx = self._split(self.obj.jacobian(z))
        w = diags(robust_weights(np.abs(r), self.k, self.loss))
        return r, jp, jx, w, splu((jx.T @ w @ jx).tocsc())

    def solve_poses(self, p: Array) -> Array:
        """Poses minimising the robustly weighted objective for fixed ``p`` (Gauss-Newton)."""
        x = self.x.copy()
        for _ in range(self.solver.pose_iterations):
            r, _, jx, w, lu = self._normal(np.concatenate([p, x]))
            dx = -lu.solve(jx.T @ (w @ r))
            x = x + dx
            if np.max(np.abs(dx)) < self.solver.pose_tol:
                break
        self.x = x
        return x

    def fun(self, p: Array) -> Array:
        """Whitened residuals at ``p`` with the best poses for it."""
        return self.obj.residuals(np.concatenate([p, self.solve_poses(p)]))

    def jac(self, p: Array) -> Array:
        """Kaufman's projected Jacobian ``(I - Jx (Jx' W Jx)^-1 Jx' W) Jp``, shape (m, P)."""
        _, jp, jx, w, lu = self._normal(np.concatenate([p, self.x]))
        return np.asarray(jp - jx @ lu.solve(jx.T @ (w @ jp)))


def solve_lsq(
    runs: Sequence[RunData], layout: Layout, p0: Array, beta: Array,
    options: EstimationOptions, log: Callable[[str], None] = lambda m: None,
) -> Solution:
    """Minimise the factor graph's objective with ``scipy.optimize.least_squares``.

    The poses are eliminated by variable projection: for every calibration vector the best
    poses are found by sparse Gauss-Newton (scipy.sparse), and ``least_squares`` (trust region)
    works on the calibration alone with the projected analytic Jacobian. Pass ``k`` uses loss
    phase ``k`` of :func:`calib.estimate.robust.loss_phases` (the last one from then on);
    between passes the whitening is refreshed at the new point and the run consistency
    checked. The passes stop once a pass after the first, in the final loss, down-weighted no
    further run.
    """
    t_start = time.perf_counter()
    sp = options.solver
    obj = Objective(runs, layout, p0, beta, options)
    z = obj.initial(p0)
    proj = _Projected(obj, z, options)
    p = np.asarray(p0, dtype=float).copy()
    phases = loss_phases(options.loss)
    iterations, status, message, cost = 0, "max-iterations", "iteration limit reached", np.nan
    for k in range(sp.max_passes):
        if iterations >= sp.max_iterations:
            status, message = "max-iterations", "iteration limit reached"
            break
        proj.loss = phases[min(k, len(phases) - 1)]
        res, used, status = least_squares_pass(proj.fun, proj.jac, p, proj.loss, options,
                                               sp.max_iterations - iterations,
                                               final=k >= len(phases) - 1,
                                               n_eliminated=3 * int(sum(obj.sizes))
                                               + obj.n_empty_rows)
        iterations += used
        message, cost = str(res.message), float(res.cost)
        p = res.x
        proj.solve_poses(p)
        z = np.concatenate([p, proj.x])
        log(f"lsq: pass {k + 1} ({proj.loss}): cost {cost:.6g} after {used} iterations")
        if k == 0 and options.estimate_noise:
            # The noise the residuals show, as graph's first phase takes it (one rule).
            odo, moc = obj.norms(z)
            norms = np.concatenate(odo + moc)
            n_dof = norms.size * 3 - layout.size - 3 * int(sum(obj.sizes)) - obj.n_empty_rows
            jac = np.asarray(res.jac, dtype=float)
            try:
                cov = np.linalg.inv(jac.T @ jac) * max(2.0 * cost / max(n_dof, 1), 1.0)
                std = np.sqrt(np.maximum(np.diag(cov), 0.0))
            except np.linalg.LinAlgError:
                std = np.full(layout.size, np.inf)
            noise = next_noise(runs, layout, p, beta, options.noise, options, norms, n_dof,
                               std)
            if noise != options.noise:
                log(f"lsq: noise from the residuals: {describe_noise(noise)}")
                options = replace(options, noise=noise)
                scale_kept = obj.run_scale
                obj = Objective(runs, layout, p, beta, options)
                obj.run_scale = scale_kept
                z = np.concatenate([p, obj.initial(p)[layout.size:]])
                proj = _Projected(obj, z, options)
                proj.solve_poses(p)
                z = np.concatenate([p, proj.x])
        per_dof, dof = obj.run_dof_chi2(z)
        scale = run_scales(per_dof, options.run_outlier_ratio, dof)
        changed = bool(np.any(scale > obj.run_scale))
        obj.run_scale = np.maximum(obj.run_scale, scale)
        obj.refresh(z)
        if status != "converged" or (k >= max(1, len(phases) - 1) and not changed):
            break
    else:  # every pass converged, but the passes never settled (final loss, runs unchanged)
        status, message = "max-iterations", pass_limit_message(sp.max_passes)
    r = obj.residuals(z)
    jac = obj.jacobian(z)
    wts = robust_weights(np.abs(r), options.robust_k, proj.loss)
    jw = jac.multiply(np.sqrt(wts)[:, None]).tocsc()
    # Information of p with the poses marginalised: Schur complement of the normal matrix.
    n_p = layout.size
    h = (jw.T @ jw).tocsc()
    hpp = h[:n_p, :n_p].toarray()
    hpx = h[:n_p, n_p:].toarray()
    info = hpp - hpx @ splu(h[n_p:, n_p:].tocsc()).solve(hpx.T)

    def run_scores() -> tuple[Array, Array]:
        """Per run: the calibration's information and score with that run's poses eliminated."""
        rw = np.sqrt(wts) * r
        jr = jw.tocsr()
        row = 0
        infos, scores = [], []
        d = 4 if layout.has_gyro else 3
        for k, m in enumerate(obj.sizes):
            n_rows = d * (m - 1) + 3 * m
            c0 = int(obj.offsets[k])
            blk = jr[row: row + n_rows]
            a_p = blk[:, :n_p].toarray()
            a_x = blk[:, c0: c0 + 3 * m].tocsc()
            proj_p = a_x @ splu((a_x.T @ a_x).tocsc()).solve(a_x.T @ a_p)
            b = rw[row: row + n_rows]
            infos.append(a_p.T @ (a_p - proj_p))
            scores.append(a_p.T @ b - proj_p.T @ b)
            row += n_rows
        return np.array(infos), np.array(scores)

    fit = Fit(
        p=p, information=0.5 * (info + info.T), weighted_chi2=float(np.sum(wts * r**2)),
        dof=r.size - obj.n_empty_rows - z.size, run_chi2=obj.run_chi2(z), run_scale=obj.run_scale,
        run_scores=run_scores, status=status, message=message, iterations=iterations,
        cost=cost, outlier_fraction=float(np.mean(np.abs(r) > options.robust_k)),
        extra={"poses": obj.split(z)[1], "noise": options.noise,
               "outliers": outlier_report(runs, *obj.norms(z), options.robust_k)},
    )
    return finish("lsq", fit, runs, t_start, log)
