"""The ``windowed`` back end: poses fixed to the mocap, relative poses over windows.

A classic, cheaper formulation in which the poses are not variables: each window of about
``options.window_s`` runs from one mocap pose to another, and its residual compares the mocap
relative pose with the one the ticks predict (the same
:func:`calib.estimate.residuals.odometry_terms` as the other back ends, with several mocap
intervals per window). The residual covariance adds the mocap noise of both ends to the
propagated tick noise. Less efficient than ``graph`` on clean data, but an error that is
correlated over a few tenths of a second (real slip, latency, roller ripple) stays inside one
window instead of being read as many independent ones.

The passes and the robust loss are those of ``lsq`` (:func:`calib.estimate.lsq.least_squares_pass`):
pass ``k`` uses loss phase ``k`` of :func:`calib.estimate.robust.loss_phases` (Huber, then by
default Cauchy); before each pass the whitening is refreshed at the current parameters, after it
the runs far less consistent than the others are down-weighted. The Cauchy phase was measured
against Huber alone: on the OptiOdom reference split it moves no parameter by more than 0.2 std
and the held-out errors by 0.3 mm; on 16 synthetic 30 s runs with mocap glitches and slip
bursts it lowers the RMSE by 2-11 %; on clean runs it changes nothing beyond noise.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence

import numpy as np

from calib.errors import EstimationError
from calib.estimate.consistency import run_scales
from calib.estimate.lsq import least_squares_pass
from calib.estimate.noise import NoiseModel, residual_scale, scaled_noise, whiten
from calib.estimate.options import EstimationOptions
from calib.estimate.problem import Layout, RunData, window_group
from calib.estimate.residuals import OdometryTerms, base_poses, odometry_terms
from calib.estimate.robust import loss_phases, robust_weights
from calib.estimate.solution import Fit, Solution, finish
from calib.types import Array

__all__ = ["solve_windowed"]


def window_cov(run: RunData, t: OdometryTerms, noise: NoiseModel) -> Array:
    """Covariance of each window's residual, (W, 3, 3): the odometry's plus the priors' of the
    window's two fixed poses (mocap noise and stamp jitter)."""
    sig_m = noise.prior_covariance(run.stamp_basis)  # (M, 3, 3)
    return t.cov + t.ja @ sig_m[t.ia] @ t.ja.transpose(0, 2, 1) \
        + t.jb @ sig_m[t.ib] @ t.jb.transpose(0, 2, 1)


def scaled_window_noise(runs: Sequence[RunData], layout: Layout, p: Array, beta: Array,
                        options: EstimationOptions) -> NoiseModel:
    """The configured levels times one robust factor the windows' residuals show at ``p``.

    What ``auto`` weighs the windows with when it turns to this back end (not the variance
    components' levels: :func:`calib.estimate.noise.scaled_noise` says why). Twice, as the
    quantisation share is not scaled.
    """
    noise = options.noise
    groups = [window_group(r, options.window_s) for r in runs]
    for _ in range(2):
        norms_all = []
        for k, run in enumerate(runs):
            poses, _ = base_poses(run, layout, p)
            t = odometry_terms(run, k, layout, p, poses, beta, noise, groups[k])
            r = np.einsum("wab,wb->wa", whiten(window_cov(run, t, noise)), t.e)
            norms_all.append(np.linalg.norm(r, axis=1))
        norms = np.concatenate(norms_all)
        dof = 3 * norms.size - layout.size
        scale = residual_scale(norms, options.robust_k, dof / (3.0 * norms.size))
        noise = scaled_noise(noise, options.noise, scale, dof, options.solver.noise_significance)
    return noise


def solve_windowed(
    runs: Sequence[RunData], layout: Layout, p0: Array, beta: Array,
    options: EstimationOptions, log: Callable[[str], None] = lambda m: None,
) -> Solution:
    """Solve the windowed least-squares problem from ``p0`` (poses fixed to the mocap).

    The passes stop once a pass after the first, in the final loss, moved no parameter by more
    than ``options.solver.pass_step_tol`` (relative) and down-weighted no further run.
    """
    if layout.has_gyro:
        raise EstimationError("the gyro needs pose variables between the fixes, which the "
                              "windowed estimator does not have: use --estimator graph or lsq")
    t_start = time.perf_counter()
    sp = options.solver
    noise = options.noise
    groups = [window_group(r, options.window_s) for r in runs]
    run_scale = np.ones(len(runs))
    p = np.asarray(p0, dtype=float).copy()
    whitening: list[Array] = []
    # The terms at the last parameters asked for: least_squares asks for the residuals and
    # then the Jacobian at the same point, and a pass starts where the whitening was refreshed.
    last: dict[bytes, list[tuple[OdometryTerms, Array]]] = {}

    def run_terms(p: Array) -> list[tuple[OdometryTerms, Array]]:
        key = p.tobytes()
        if key not in last:
            last.clear()
            out = []
            for k, run in enumerate(runs):
                poses, dpm = base_poses(run, layout, p)
                out.append((odometry_terms(run, k, layout, p, poses, beta, noise, groups[k]),
                            dpm))
            last[key] = out
        return last[key]

    def refresh(p: Array) -> None:
        whitening.clear()
        for k, (run, (t, _)) in enumerate(zip(runs, run_terms(p), strict=True)):
            whitening.append(whiten(window_cov(run, t, noise) * run_scale[k]))

    def terms(p: Array, want_jac: bool) -> tuple[Array, Array | None, list[Array]]:
        rs, js, per_run = [], [], []
        for k, (t, dpm) in enumerate(run_terms(p)):
            wl = whitening[k]
            r = np.einsum("wab,wb->wa", wl, t.e)
            rs.append(r.ravel())
            per_run.append(r)
            if want_jac:
                jp = t.jp.copy()
                if layout.marker:
                    jp[:, :, layout.marker_slice] += t.ja @ dpm[t.ia] + t.jb @ dpm[t.ib]
                js.append((wl @ jp).reshape(-1, layout.size))
        return np.concatenate(rs), (np.concatenate(js) if want_jac else None), per_run

    def fun(x: Array) -> Array:
        return terms(x, False)[0]

    def jac(x: Array) -> Array | None:
        return terms(x, True)[1]

    phases = loss_phases(options.loss)
    loss = phases[0]
    iterations, status, message, cost = 0, "max-iterations", "iteration limit reached", np.nan
    for k in range(sp.max_passes):
        if iterations >= sp.max_iterations:
            status, message = "max-iterations", "iteration limit reached"
            break
        loss = phases[min(k, len(phases) - 1)]
        refresh(p)
        res, used, status = least_squares_pass(fun, jac, p, loss, options,
                                               sp.max_iterations - iterations,
                                               final=k >= len(phases) - 1)
        iterations += used
        message, cost = str(res.message), float(res.cost)
        step = np.abs(res.x - p)
        p = res.x
        log(f"windowed: pass {k + 1} ({loss}): cost {cost:.6g} after {used} iterations")
        _, _, per_run = terms(p, False)
        new_scale = run_scales([float(np.mean(r**2)) for r in per_run],
                               options.run_outlier_ratio, [float(r.size) for r in per_run])
        settled = bool(np.all(step <= sp.pass_step_tol * (1 + np.abs(p))))
        if status != "converged" or (k >= max(1, len(phases) - 1) and settled
                                     and np.all(new_scale == run_scale)):
            break
        run_scale = np.maximum(run_scale, new_scale)
    refresh(p)
    r, jmat, per_run = terms(p, True)
    assert jmat is not None
    # Gauss-Newton information with the robust weights of the final residuals.
    wts = robust_weights(np.abs(r), options.robust_k, loss)
    jw = jmat * wts[:, None]
    rows = np.cumsum([0] + [rr.size for rr in per_run])

    def run_scores() -> tuple[Array, Array]:
        """Per run information and score of the calibration (no poses to eliminate)."""
        infos = np.array([jw[a:b].T @ jmat[a:b] for a, b in itertools.pairwise(rows)])
        scores = np.array([jw[a:b].T @ r[a:b] for a, b in itertools.pairwise(rows)])
        return infos, scores

    fit = Fit(
        p=p, information=jw.T @ jmat, weighted_chi2=float(np.sum(wts * r**2)),
        dof=r.size - layout.size, run_chi2=[float(np.mean(rr**2)) for rr in per_run],
        run_scale=run_scale, run_scores=run_scores, status=status, message=message,
        iterations=iterations, cost=cost,
        outlier_fraction=float(np.mean(np.abs(r) > options.robust_k)),
        extra={"windows": int(r.size // 3), "window_groups": groups, "noise": noise},
    )
    return finish("windowed", fit, runs, t_start, log)
