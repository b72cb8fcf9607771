"""The ``graph`` back end: Pose2 variables at the mocap stamps plus one calibration variable.

Factors: a prior per mocap pose (``X * M - Z``, with the marker offset ``M`` from the
calibration variable when it is estimated) and, between consecutive poses, an odometry factor
whose prediction depends on the calibration through the tick increments
(:mod:`calib.estimate.terms`); its noise comes from tick quantisation and the wheel-slip model
(:mod:`calib.estimate.noise`).

GTSAM's own optimisers call a Python ``CustomFactor`` once per factor and iteration, which
makes a large graph slow (``benchmarks/bench_gtsam_customfactor.py`` measures it against this
design; the README quotes the figure). So the linearisation is vectorised in numpy (the same
residual and Jacobian code as ``lsq``), each factor becomes a whitened ``gtsam.JacobianFactor``
on the keys it touches, and Levenberg-Marquardt is driven from Python: GTSAM eliminates the
sparse linear system at every step (sequential elimination, poses in chain order, the
calibration last) and ``gtsam.Marginals`` gives the calibration covariance at the optimum.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import gtsam
import numpy as np

from calib.errors import EstimateUnreliable
from calib.estimate.consistency import run_scales
from calib.estimate.noise import NoiseModel, describe_noise, whiten
from calib.estimate.options import EstimationOptions
from calib.estimate.outliers import outlier_report
from calib.estimate.problem import Layout, RunData
from calib.estimate.robust import loss_phases, robust_cost, robust_weights
from calib.estimate.solution import Fit, Solution, finish
from calib.estimate.terms import (
    base_poses,
    mocap_terms,
    odometry_terms,
    prior_weights,
    retract,
    right_chart,
)
from calib.estimate.variance import next_noise
from calib.types import Array, IntArray, LossName

CAL = gtsam.symbol("c", 0)
#: Poses per proxy of the calibration variable (see :func:`_gaussian_graph`).
SEGMENT = 500


def pose_key(i: int) -> int:
    """GTSAM key of the i-th pose (runs concatenated)."""
    return gtsam.symbol("x", i)


@dataclass
class _Linear:
    """The whitened, robustly weighted linear system at one linearisation point."""

    # odometry: (W, 3, 3) blocks for start, end, (W, 3, P) for the calibration, (W, 3) rhs
    oa: Array
    ob: Array
    oc: Array
    orhs: Array
    o_ka: IntArray
    o_kb: IntArray
    # mocap priors: (M, 3, 3) pose block, (M, 3, P) calibration block, (M, 3) rhs
    ma: Array
    mc: Array
    mrhs: Array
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


def _robust(norm: Array, k: float, loss: LossName) -> tuple[Array, float, float, int]:
    """Row scale sqrt(w) (shape (W, 1, 1)), robust cost, weighted chi^2 and outlier count."""
    w = robust_weights(norm, k, loss)
    return (np.sqrt(w)[:, None, None], robust_cost(norm, k, loss), float(np.sum(w * norm**2)),
            int(np.sum(norm > k)))


def _linearize(
    runs: Sequence[RunData], layout: Layout, p: Array, poses: list[Array], beta: Array,
    noise: NoiseModel, robust_k: float, run_scale: Array, offsets: list[int],
    loss: LossName = "huber",
) -> _Linear:
    oa, ob, oc, orhs, ka, kb, ma, mc, mrhs = ([] for _ in range(9))
    cost, wr2, chi2, n_down, n_f, n_rows = 0.0, 0.0, [], 0, 0, 0
    dof_run: list[float] = []
    chi2_total: list[float] = []
    odo_norms: list[Array] = []
    moc_norms: list[Array] = []
    for k, run in enumerate(runs):
        x = poses[k]
        chart = right_chart(x)
        t = odometry_terms(run, k, layout, p, x, beta, noise, 1)
        wl = whiten(t.cov * run_scale[k])
        r = np.einsum("wab,wb->wa", wl, t.e)
        norm = np.linalg.norm(r, axis=1)
        odo_norms.append(norm)
        sw, c_, w_, d_ = _robust(norm, robust_k, loss)
        cost, wr2, n_down = cost + c_, wr2 + w_, n_down + d_
        chi2_odo = float(np.sum(norm**2))
        oa.append(sw * (wl @ t.ja @ chart[t.ia]))
        ob.append(sw * (wl @ t.jb @ chart[t.ib]))
        oc.append(sw * (wl @ t.jp))
        orhs.append(-sw[:, :, 0] * r)
        ka.append(t.ia + offsets[k])
        kb.append(t.ib + offsets[k])
        e, jx, jm = mocap_terms(run, layout, p, x)
        wm = prior_weights(run, noise)  # (M', 3, 3), zero at knots
        rm = np.einsum("mab,mb->ma", wm, e)
        mnorm = np.linalg.norm(rm, axis=1)
        moc_norms.append(mnorm)
        msw, c_, w_, d_ = _robust(mnorm, robust_k, loss)
        cost, wr2, n_down = cost + c_, wr2 + w_, n_down + d_
        ma.append(msw * (wm @ jx @ chart))
        jc = np.zeros((x.shape[0], 3, layout.size))
        if layout.marker:
            jc[:, :, layout.marker_slice] = wm @ jm
        mc.append(msw * jc)
        mrhs.append(-msw[:, :, 0] * rm)
        # Per run: whitened chi^2 per residual over both factor kinds.
        rows = t.n_rows + 3 * int(run.prior.sum())
        chi2_total.append(chi2_odo + float(np.sum(mnorm**2)))
        chi2.append(chi2_total[-1] / rows)
        dof_run.append(float(rows - 3 * run.n_poses))
        n_f += t.e.shape[0] + int(run.prior.sum())
        n_rows += rows
    cat = np.concatenate
    oc_all, mc_all = cat(oc), cat(mc)
    # The calibration variable in units of its own Jacobian column norms: lengths in metres
    # give whitened columns 1e2-1e4 times the skews' (for two poses per run, one factor
    # spanning a whole run), where GTSAM's elimination of the constrained proxy ties judges a
    # well-posed system indeterminate; scaled to unit columns it does not.
    norm = np.sqrt(np.sum(oc_all**2, axis=(0, 1)) + np.sum(mc_all**2, axis=(0, 1)))
    scale = np.where(norm > 0.0, 1.0 / np.where(norm > 0.0, norm, 1.0), 1.0)
    return _Linear(cat(oa), cat(ob), oc_all * scale, cat(orhs), cat(ka), cat(kb), cat(ma),
                   mc_all * scale, cat(mrhs), cost, wr2, chi2, chi2_total, dof_run, odo_norms,
                   moc_norms, n_down, n_f, n_rows, scale)


def proxy_key(j: int) -> int:
    """GTSAM key of the calibration proxy of pose segment ``j``."""
    return gtsam.symbol("s", j)


def _gaussian_graph(lin: _Linear, n_poses: int, damping: float = 0.0) -> gtsam.GaussianFactorGraph:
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


def _covariance(lin: _Linear, n_poses: int) -> Array:
    """Marginal covariance of the calibration at ``lin`` (no damping), shape (P, P).

    In the calibration's own units (the system's scaled variable mapped back). Raises
    RuntimeError when the system is indeterminant.
    """
    size = lin.oc.shape[2]
    cov = _calibration_covariance(_gaussian_graph(lin, n_poses, 0.0), n_poses, size)
    return cov * np.outer(lin.cal_scale, lin.cal_scale)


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
    lin = _linearize(runs, layout, p, poses, beta, options.noise, options.robust_k,
                     np.ones(len(runs)), offsets, options.loss)
    return _run_scores(lin, runs)


def _run_scores(lin: _Linear, runs: Sequence[RunData]) -> tuple[Array, Array]:
    """Per run, the calibration's information and score with that run's poses eliminated.

    Returns ``(infos (R, P, P), scores (R, P))``. At the optimum the scores sum to zero; their
    spread across runs is what the cluster covariance uses.
    """
    infos, scores = [], []
    o0 = m0 = 0
    for run in runs:
        m = run.n_poses
        w = m - 1
        sub = replace(
            lin, oa=lin.oa[o0:o0 + w], ob=lin.ob[o0:o0 + w], oc=lin.oc[o0:o0 + w],
            orhs=lin.orhs[o0:o0 + w], o_ka=lin.o_ka[o0:o0 + w] - m0,
            o_kb=lin.o_kb[o0:o0 + w] - m0, ma=lin.ma[m0:m0 + m], mc=lin.mc[m0:m0 + m],
            mrhs=lin.mrhs[m0:m0 + m])
        _, rest = _gaussian_graph(sub, m, 0.0).eliminatePartialSequential(_pose_ordering(m))
        a, b = gtsam.JacobianFactor(rest).jacobian()
        d = lin.cal_scale  # back from the scaled variable to the calibration's units
        infos.append((a.T @ a) * np.outer(1.0 / d, 1.0 / d))
        scores.append((a.T @ b) / d)
        o0, m0 = o0 + w, m0 + m
    return np.array(infos), np.array(scores)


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

    def linearize(p: Array, poses: list[Array]) -> _Linear:
        return _linearize(runs, layout, p, poses, beta, noise, options.robust_k, run_scale,
                          offsets, phases[phase])

    def calibration_std(lin: _Linear) -> Array:
        """Marginal std of the calibration at ``lin`` times sqrt(max(vf, 1)), shape (P,)."""
        try:
            c0 = _covariance(lin, n_poses)
        except RuntimeError:
            return np.full(layout.size, np.inf)
        return np.sqrt(np.maximum(np.diag(c0), 1e-300) * max(variance_factor(lin), 1.0))

    def variance_factor(lin: _Linear) -> float:
        return lin.weighted_chi2 / max(dof, 1)

    lin = linearize(p, poses)
    dof = lin.n_rows - (3 * n_poses + layout.size)
    checked_runs = False
    sd: Array | None = None  # recomputed after every re-linearisation
    # Eliminate the poses along each run's chain, segment by segment, the calibration last:
    # linear fill-in (COLAMD, GTSAM's default, is slower on this arrow-shaped graph), and
    # sequential elimination scales better here than multifrontal.
    ordering = _pose_ordering(n_poses)
    ordering.push_back(CAL)
    pose_keys = list(_pose_keys(n_poses))
    for it in range(1, sp.max_iterations + 1):
        last_phase = phase + 1 == len(phases)
        step_tol = sp.step_tol_sigma * (1.0 if last_phase else sp.start_step_factor)
        t0 = time.perf_counter()
        gfg = _gaussian_graph(lin, n_poses, lam)
        t1 = time.perf_counter()
        try:
            delta = gfg.eliminateSequential(ordering).optimize()
        except RuntimeError:  # indeterminant at this damping: damp more
            lam *= sp.damping_factor
            if lam > sp.max_damping:
                status, message = "failed", "the linear system stays singular"
                break
            continue
        dc = np.asarray(delta.at(CAL)) * lin.cal_scale
        v_all = np.asarray(delta.vector(pose_keys)).reshape(-1, 3)
        new_poses = [retract(poses[k], v_all[offsets[k]: offsets[k] + run.n_poses])
                     for k, run in enumerate(runs)]
        p_new = p + dc
        t2 = time.perf_counter()
        lin_new = linearize(p_new, new_poses)
        t_lin += time.perf_counter() - t2 + (t1 - t0)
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
        cov = _covariance(lin, n_poses)
    except RuntimeError as exc:  # an indeterminant system: a gauge the data cannot fix
        raise EstimateUnreliable(
            "the factor graph is singular at the estimate: some parameters form a gauge the "
            "data cannot fix (for instance per-wheel arms with --marker-offset) "
            f"({gtsam_reason(exc)})") from None
    fit = Fit(
        p=p, information=np.asarray(np.linalg.pinv(cov), dtype=np.float64),
        weighted_chi2=lin.weighted_chi2,
        dof=dof, run_chi2=lin.chi2_run,
        run_scale=run_scale, run_scores=lambda: _run_scores(lin, runs), status=status,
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
    lin = _linearize(runs, layout, p, poses, beta, options.noise, np.inf, np.ones(len(runs)),
                     offsets)
    return _covariance(lin, n_poses)
