"""The ``graph`` back end: Pose2 variables at the mocap stamps plus one calibration variable.

Factors: a prior per mocap pose (``X * M - Z``, with the marker offset ``M`` from the
calibration variable when it is estimated) and, between consecutive poses, an odometry factor
whose prediction depends on the calibration through the tick increments
(:mod:`calib.estimate.residuals`); its noise comes from tick quantisation and the wheel-slip model
(:mod:`calib.estimate.noise`).

GTSAM's own optimisers call a Python ``CustomFactor`` once per factor and iteration, which
makes a large graph slow (``benchmarks/bench_gtsam_customfactor.py`` measures it against this
design; the README quotes the figure). So the linearisation is vectorised in numpy (the same
residual and Jacobian code as ``lsq``) and Levenberg-Marquardt is driven from Python.

The linear system of a step, its banded solve and the marginal covariance are in
:mod:`calib.estimate.graph_system`; this module drives Levenberg-Marquardt over it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from calib.errors import EstimateUnreliable
from calib.estimate import graph_system as system
from calib.estimate.consistency import run_scales
from calib.estimate.graph_system import CAL, pose_key
from calib.estimate.noise import describe_noise
from calib.estimate.options import EstimationOptions
from calib.estimate.outliers import outlier_report
from calib.estimate.problem import Layout, RunData
from calib.estimate.residuals import (
    OdometryTerms,
    base_poses,
    retract,
)
from calib.estimate.robust import loss_phases
from calib.estimate.solution import Fit, Solution, finish
from calib.estimate.variance import next_noise
from calib.types import Array

__all__ = ["CAL", "gtsam_reason", "marginal_covariance", "pose_key", "run_scores", "solve_graph"]


def run_scores(runs: Sequence[RunData], layout: Layout, p: Array, poses: list[Array],
               beta: Array, options: EstimationOptions) -> tuple[Array, Array]:
    """Per run, the calibration's information and score at ``p``, that run's poses eliminated.

    The graph's whitened, robustly weighted (``options.robust_k``, ``options.loss``) linear
    system at ``(p, poses)``, every run at scale 1, split by run.

    Parameters
    ----------
    runs : sequence of RunData
        Runs (or time blocks of runs) taken as independent clusters.
    layout : Layout
    p : ndarray, shape (P,)
        Full estimation vector.
    poses : list of ndarray, shape (M_k, 3)
        Base poses of each run at its mocap stamps.
    beta : ndarray, shape (n,)
        Nominal drive directions, rad.
    options : EstimationOptions
        Noise model and robust loss.

    Returns
    -------
    infos : ndarray, shape (R, P, P)
    scores : ndarray, shape (R, P)
        At the optimum the scores sum to zero; their spread across runs is what the cluster
        covariance (:func:`calib.estimate.consistency.cluster_inflation`) uses.
    """
    offsets = [int(o) for o in np.cumsum([0] + [r.n_poses for r in runs])[:-1]]
    lin = system.linearize(runs, layout, p, poses, beta, options.noise, options.robust_k,
                           np.ones(len(runs)), offsets, options.loss)
    return system.run_scores_at(lin, runs)


def gtsam_reason(exc: BaseException) -> str:
    """The first paragraph of a GTSAM exception's message, on one line.

    GTSAM's indeterminant-system message starts with a newline and goes on for a paragraph of
    advice; its first paragraph names the variable.
    """
    text = str(exc).strip()
    first = text.split("\n\n")[0] if text else ""
    return " ".join(first.split()) or type(exc).__name__


def solve_graph(
    runs: Sequence[RunData], layout: Layout, p0: Array, beta: Array,
    options: EstimationOptions, log: Callable[[str], None] = lambda m: None,
) -> Solution:
    """Maximum-likelihood calibration and poses by Levenberg-Marquardt over the factor graph.

    One iteration solves the damped linear system once; an accepted step lowers the robust
    cost and the damping, a rejected one raises the damping. The loss phases of
    :func:`calib.estimate.robust.loss_phases` run in turn, each until converged: the relative
    cost change is below the tolerance, or every calibration step is below
    ``solver.step_tol_sigma`` (``solver.start_step_factor`` times that for
    a phase that only starts the next) of its standard deviation, the marginal one times the
    square root of the variance factor when that exceeds 1, recomputed after every
    re-linearisation; a rejected step that small counts as converged too. With
    ``options.estimate_noise``, the first phase re-estimates the noise levels from the
    residuals whenever it has converged (:func:`scaled_noise`, never below ``options.noise``)
    and goes on at the new levels while they change. The run consistency check down-weights
    odd runs once, when the fit has settled.
    """
    t_start = time.perf_counter()
    sp = options.solver
    noise = options.noise
    p = np.asarray(p0, dtype=float).copy()
    poses = [base_poses(r, layout, p)[0] for r in runs]
    offsets = list(np.cumsum([0] + [r.n_poses for r in runs])[:-1])
    n_poses = sum(r.n_poses for r in runs)
    run_scale = np.ones(len(runs))
    lam = sp.initial_damping
    status, message, it = "max-iterations", "iteration limit reached", 0
    t_lin = t_solve = 0.0
    phases = loss_phases(options.loss)
    phase = 0
    noise_updates = 0 if options.estimate_noise else sp.max_noise_updates

    terms_cache: dict[int, tuple[bytes, OdometryTerms]] = {}

    def linearize(p: Array, poses: list[Array]) -> system.Linear:
        return system.linearize(runs, layout, p, poses, beta, noise, options.robust_k,
                                run_scale, offsets, phases[phase], terms_cache)

    def calibration_std(lin: system.Linear) -> Array:
        """Marginal std of the calibration at ``lin`` times sqrt(max(vf, 1)), shape (P,)."""
        try:
            c0 = system.covariance(lin, n_poses)
        except RuntimeError:
            return np.full(layout.size, np.inf)
        return np.sqrt(np.maximum(np.diag(c0), 1e-300) * max(variance_factor(lin), 1.0))

    def variance_factor(lin: system.Linear) -> float:
        return lin.weighted_chi2 / max(dof, 1)

    lin = linearize(p, poses)
    dof = lin.n_rows - (3 * n_poses + layout.size)
    checked_runs = False
    sd: Array | None = None  # recomputed after every re-linearisation
    for it in range(1, sp.max_iterations + 1):
        last_phase = phase + 1 == len(phases)
        step_tol = sp.step_tol_sigma * (1.0 if last_phase else sp.start_step_factor)
        t1 = time.perf_counter()
        try:
            dc_scaled, v_all = system.damped_step(lin, n_poses, lam)
        except RuntimeError:  # indeterminant at this damping: damp more
            lam *= sp.damping_factor
            if lam > sp.max_damping:
                status, message = "failed", "the linear system stays singular"
                break
            continue
        dc = dc_scaled * lin.cal_scale
        new_poses = [retract(poses[k], v_all[offsets[k]: offsets[k] + run.n_poses])
                     for k, run in enumerate(runs)]
        p_new = p + dc
        t2 = time.perf_counter()
        lin_new = linearize(p_new, new_poses)
        t_lin += time.perf_counter() - t2
        t_solve += t2 - t1
        if sd is None:
            sd = calibration_std(lin)
        small_step = bool(np.all(np.abs(dc) <= step_tol * sd))
        if lin_new.cost > lin.cost:
            lam *= sp.damping_factor
            log(f"graph: iteration {it}: step rejected (lambda {lam:.1e})")
            if small_step:  # no lower cost within a tiny step: settled
                rel = 0.0
            elif lam > sp.max_damping:
                status, message = "failed", "Levenberg-Marquardt could not reduce the cost"
                break
            else:
                continue
        else:
            rel = (lin.cost - lin_new.cost) / max(lin.cost, 1e-300)
            p, poses, lin = p_new, new_poses, lin_new
            lam = max(lam / sp.damping_factor, sp.min_damping)
            log(f"graph: iteration {it}: cost {lin.cost:.6g}, step {np.max(np.abs(dc) / sd):.2g} "
                f"std (lambda {lam:.1e})")
        converged = rel < (sp.cost_tol if last_phase else sp.start_cost_tol) or small_step
        # Converged to the final tolerances (what the run check waits for).
        strict = rel < sp.cost_tol or bool(np.all(np.abs(dc) <= sp.step_tol_sigma * sd))
        # The run consistency check: once the fit has converged to the final tolerances, or
        # settled (every step below one std) after solver.run_check_iteration iterations,
        # runs far less consistent than the median run are down-weighted, once, before the
        # noise is scaled to the residuals (so that one bad run does not set the scale). A
        # check at the loose convergence of a phase that only starts the next judged runs by
        # residuals still on their way down: it down-weighted a run of 18 % of simulated
        # calibrations from pose fixes with a gyro, none at the final tolerances.
        pending = not checked_runs and len(runs) > 1
        settled = it >= sp.run_check_iteration and bool(np.all(np.abs(dc) <= sd))
        if pending and not (strict or settled) and converged:
            continue  # phase converged loosely: on to the final tolerances for the check
        if pending and (strict or settled):
            checked_runs = True
            per_dof = [c / max(d, 1.0) for c, d in zip(lin.chi2_total_run, lin.dof_run,
                                                       strict=True)]
            new_scale = run_scales(per_dof, options.run_outlier_ratio, lin.dof_run)
            if np.any(new_scale > 1.0):
                run_scale = new_scale
                names = [runs[int(i)].name for i in np.flatnonzero(new_scale > 1.0)]
                log(f"graph: down-weighting runs {names}")
                lin, sd = linearize(p, poses), None
                continue
        if converged and phase == 0 and noise_updates < sp.max_noise_updates:
            # The first phase has settled: do the residuals show the configured noise
            # levels? If not, go on at the levels they show.
            noise_updates += 1
            norms = np.concatenate(lin.odo_norms + lin.moc_norms)
            new_noise = next_noise(runs, layout, p, beta, noise, options, norms, dof,
                                   calibration_std(lin))
            if new_noise != noise:
                noise = new_noise
                log(f"graph: noise from the residuals: {describe_noise(noise)}")
                lin, sd = linearize(p, poses), None
                continue
            noise_updates = sp.max_noise_updates  # settled: no further estimation
        if converged and not last_phase:
            phase += 1
            log(f"graph: switching to the {phases[phase]} loss")
            lin, sd = linearize(p, poses), None
            continue
        if converged:
            why = f"relative cost change {rel:.1e}" if not small_step else \
                f"calibration step below {step_tol:g} std"
            status, message = "converged", why
            break
    # Covariance of the calibration variable at the optimum (no damping).
    try:
        cov = system.covariance(lin, n_poses)
    except RuntimeError as exc:  # an indeterminant system: a gauge the data cannot fix
        raise EstimateUnreliable(
            "the factor graph is singular at the estimate: some parameters form a gauge the "
            "data cannot fix (for instance per-wheel arms with --marker-offset) "
            f"({gtsam_reason(exc)})") from None
    fit = Fit(
        p=p, information=np.asarray(np.linalg.pinv(cov), dtype=np.float64),
        weighted_chi2=lin.weighted_chi2,
        dof=dof, run_chi2=lin.chi2_run,
        run_scale=run_scale, run_scores=lambda: system.run_scores_at(lin, runs), status=status,
        message=message, iterations=it, cost=lin.cost,
        outlier_fraction=lin.n_down / max(lin.n_factors, 1), covariance=cov,
        extra={"seconds_linearize": t_lin, "seconds_solve": t_solve,
               "noise": noise, "poses": poses, "n_poses": n_poses, "n_factors": lin.n_factors,
               "outliers": outlier_report(runs, lin.odo_norms, lin.moc_norms,
                                          options.robust_k)},
    )
    return finish("graph", fit, runs, t_start, log)


def marginal_covariance(
    runs: Sequence[RunData], layout: Layout, p: Array, beta: Array, options: EstimationOptions,
) -> Array:
    """Covariance of the calibration variable from the graph linearised at ``p``, shape (P, P).

    The poses are the base poses implied by the runs' mocap poses; plain least squares (the
    bound has no outliers), no optimisation. Raises RuntimeError when the system is singular.
    """
    poses = [base_poses(r, layout, p)[0] for r in runs]
    offsets = list(np.cumsum([0] + [r.n_poses for r in runs])[:-1])
    n_poses = sum(r.n_poses for r in runs)
    lin = system.linearize(runs, layout, p, poses, beta, options.noise, np.inf,
                           np.ones(len(runs)), offsets)
    return system.covariance(lin, n_poses)
