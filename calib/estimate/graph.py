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
from dataclasses import dataclass, field

import numpy as np

from calib.errors import EstimateUnreliable
from calib.estimate import graph_system as system
from calib.estimate.consistency import run_scales
from calib.estimate.graph_system import CAL, pose_key
from calib.estimate.noise import NoiseModel, describe_noise
from calib.estimate.options import EstimationOptions, SolverParams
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
from calib.types import Array, LossName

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


@dataclass
class _Optimiser:
    """Levenberg-Marquardt over the graph: the current point, its linearisation and damping.

    :meth:`iterate` solves the damped system once and accepts the step when it lowers the
    robust cost (the damping goes down) or rejects it (the damping goes up); what to do between
    iterations (the run check, the noise levels, the loss phases, convergence) is the
    :class:`_Schedule`'s.
    """

    runs: Sequence[RunData]
    offsets: list[int]
    n_poses: int
    linearize: Callable[[Array, list[Array]], system.Linear]
    p: Array
    poses: list[Array]
    lam: float
    lin: system.Linear = field(init=False)
    sd: Array | None = None  # the calibration's std, recomputed after every re-linearisation
    t_lin: float = 0.0
    t_solve: float = 0.0

    def __post_init__(self) -> None:
        self.lin = self.linearize(self.p, self.poses)

    def relinearize(self) -> None:
        """Linearise again at the current point (the weights, noise or loss changed)."""
        self.lin, self.sd = self.linearize(self.p, self.poses), None

    def iterate(self, it: int, step_tol: float, sp: SolverParams, std: Callable[[], Array],
                log: Callable[[str], None]) -> _Step | None:
        """One damped step; None when the system was singular at this damping (damped more).

        Raises
        ------
        _Stop
            When the damping exceeds its limit (the system stays singular, or no step lowers
            the cost).
        """
        t1 = time.perf_counter()
        try:
            dc_scaled, v_all = system.damped_step(self.lin, self.n_poses, self.lam)
        except RuntimeError:  # indeterminant at this damping: damp more
            self.lam *= sp.damping_factor
            if self.lam > sp.max_damping:
                raise _Stop("the linear system stays singular") from None
            return None
        dc = dc_scaled * self.lin.cal_scale
        new_poses = [retract(self.poses[k], v_all[self.offsets[k]: self.offsets[k] + run.n_poses])
                     for k, run in enumerate(self.runs)]
        p_new = self.p + dc
        t2 = time.perf_counter()
        lin_new = self.linearize(p_new, new_poses)
        self.t_lin += time.perf_counter() - t2
        self.t_solve += t2 - t1
        if self.sd is None:
            self.sd = std()
        sd = self.sd
        small_step = bool(np.all(np.abs(dc) <= step_tol * sd))
        if lin_new.cost > self.lin.cost:
            self.lam *= sp.damping_factor
            log(f"graph: iteration {it}: step rejected (lambda {self.lam:.1e})")
            if small_step:  # no lower cost within a tiny step: settled
                return _Step(dc, sd, 0.0, small_step)
            if self.lam > sp.max_damping:
                raise _Stop("Levenberg-Marquardt could not reduce the cost")
            return None
        rel = (self.lin.cost - lin_new.cost) / max(self.lin.cost, 1e-300)
        self.p, self.poses, self.lin = p_new, new_poses, lin_new
        self.lam = max(self.lam / sp.damping_factor, sp.min_damping)
        log(f"graph: iteration {it}: cost {self.lin.cost:.6g}, step "
            f"{np.max(np.abs(dc) / sd):.2g} std (lambda {self.lam:.1e})")
        return _Step(dc, sd, rel, small_step)


@dataclass(frozen=True)
class _Step:
    """What an iteration did: the calibration step, its std, the relative cost change."""

    dc: Array
    sd: Array
    rel: float
    small_step: bool


class _Stop(Exception):
    """The optimiser cannot go on (its message says why)."""


@dataclass
class _Schedule:
    """What happens between iterations, in order.

    - The run consistency check: once the fit has converged to the final tolerances, or settled
      (every step below one std) after ``solver.run_check_iteration`` iterations, runs far less
      consistent than the median run are down-weighted, once, before the noise is scaled to the
      residuals (so that one bad run does not set the scale). A check at the loose convergence
      of a phase that only starts the next would judge runs by residuals still on their way
      down.
    - The noise levels: when the first phase has converged, are the residuals those of the
      configured levels? If not, the fit goes on at the levels they show
      (:func:`calib.estimate.variance.next_noise`), while they change.
    - The loss phases (:func:`calib.estimate.robust.loss_phases`), each until converged.
    """

    runs: Sequence[RunData]
    layout: Layout
    beta: Array
    options: EstimationOptions
    noise: NoiseModel
    phases: tuple[LossName, ...]
    run_scale: Array
    noise_updates: int
    phase: int = 0
    checked_runs: bool = False

    @property
    def last_phase(self) -> bool:
        """Whether the current loss phase is the last."""
        return self.phase + 1 == len(self.phases)

    def step_tol(self) -> float:
        """The phase's step tolerance, in std of the calibration."""
        sp = self.options.solver
        return sp.step_tol_sigma * (1.0 if self.last_phase else sp.start_step_factor)

    def after(self, opt: _Optimiser, step: _Step, it: int, dof: int,
              std: Callable[[], Array], log: Callable[[str], None]) -> str | None:
        """After an iteration: the convergence message when the fit is done, else None (the
        optimiser re-linearised when the weights, noise or loss changed)."""
        sp = self.options.solver
        converged = step.rel < (sp.cost_tol if self.last_phase else sp.start_cost_tol) \
            or step.small_step
        strict = step.rel < sp.cost_tol or bool(np.all(np.abs(step.dc)
                                                       <= sp.step_tol_sigma * step.sd))
        pending = not self.checked_runs and len(self.runs) > 1
        settled = it >= sp.run_check_iteration and bool(np.all(np.abs(step.dc) <= step.sd))
        if pending and not (strict or settled) and converged:
            return None  # phase converged loosely: on to the final tolerances for the check
        if pending and (strict or settled):
            self.checked_runs = True
            lin = opt.lin
            per_dof = [c / max(d, 1.0) for c, d in zip(lin.chi2_total_run, lin.dof_run,
                                                       strict=True)]
            new_scale = run_scales(per_dof, self.options.run_outlier_ratio, lin.dof_run)
            if np.any(new_scale > 1.0):
                self.run_scale = new_scale
                names = [self.runs[int(i)].name for i in np.flatnonzero(new_scale > 1.0)]
                log(f"graph: down-weighting runs {names}")
                opt.relinearize()
                return None
        if converged and self.phase == 0 and self.noise_updates < sp.max_noise_updates:
            self.noise_updates += 1
            norms = np.concatenate(opt.lin.odo_norms + opt.lin.moc_norms)
            new_noise = next_noise(self.runs, self.layout, opt.p, self.beta, self.noise,
                                   self.options, norms, dof, std())
            if new_noise != self.noise:
                self.noise = new_noise
                log(f"graph: noise from the residuals: {describe_noise(self.noise)}")
                opt.relinearize()
                return None
            self.noise_updates = sp.max_noise_updates  # settled: no further estimation
        if converged and not self.last_phase:
            self.phase += 1
            log(f"graph: switching to the {self.phases[self.phase]} loss")
            opt.relinearize()
            return None
        if converged:
            return (f"relative cost change {step.rel:.1e}" if not step.small_step else
                    f"calibration step below {self.step_tol():g} std")
        return None


def solve_graph(
    runs: Sequence[RunData], layout: Layout, p0: Array, beta: Array,
    options: EstimationOptions, log: Callable[[str], None] = lambda m: None,
) -> Solution:
    """Maximum-likelihood calibration and poses by Levenberg-Marquardt over the factor graph.

    The optimiser (:class:`_Optimiser`) takes one damped step an iteration; its schedule
    (:class:`_Schedule`) decides between iterations. The loss phases of
    :func:`calib.estimate.robust.loss_phases` run in turn, each until converged: the relative
    cost change is below the tolerance, or every calibration step is below
    ``solver.step_tol_sigma`` (``solver.start_step_factor`` times that for a phase that only
    starts the next) of its standard deviation, the marginal one times the square root of the
    variance factor when that exceeds 1, recomputed after every re-linearisation; a rejected
    step that small counts as converged too. With ``options.estimate_noise``, the first phase
    re-estimates the noise levels from the residuals whenever it has converged and goes on at
    the new levels while they change. The run consistency check down-weights odd runs once,
    when the fit has settled.
    """
    t_start = time.perf_counter()
    sp = options.solver
    p = np.asarray(p0, dtype=float).copy()
    offsets = list(np.cumsum([0] + [r.n_poses for r in runs])[:-1])
    n_poses = sum(r.n_poses for r in runs)
    schedule = _Schedule(runs, layout, beta, options, options.noise, loss_phases(options.loss),
                         np.ones(len(runs)),
                         0 if options.estimate_noise else sp.max_noise_updates)
    terms_cache: dict[int, tuple[bytes, OdometryTerms]] = {}

    def linearize(p: Array, poses: list[Array]) -> system.Linear:
        s = schedule
        return system.linearize(runs, layout, p, poses, beta, s.noise, options.robust_k,
                                s.run_scale, offsets, s.phases[s.phase], terms_cache)

    opt = _Optimiser(runs, offsets, n_poses, linearize, p,
                     [base_poses(r, layout, p)[0] for r in runs], sp.initial_damping)
    dof = opt.lin.n_rows - (3 * n_poses + layout.size)

    def calibration_std() -> Array:
        """Marginal std of the calibration at the current linearisation times
        sqrt(max(variance factor, 1)), shape (P,)."""
        lin = opt.lin
        try:
            c0 = system.covariance(lin, n_poses)
        except RuntimeError:
            return np.full(layout.size, np.inf)
        return np.sqrt(np.maximum(np.diag(c0), 1e-300)
                       * max(lin.weighted_chi2 / max(dof, 1), 1.0))

    status, message, it = "max-iterations", "iteration limit reached", 0
    for it in range(1, sp.max_iterations + 1):
        try:
            step = opt.iterate(it, schedule.step_tol(), sp, calibration_std, log)
        except _Stop as stop:
            status, message = "failed", str(stop)
            break
        if step is None:
            continue
        why = schedule.after(opt, step, it, dof, calibration_std, log)
        if why is not None:
            status, message = "converged", why
            break
    lin = opt.lin
    # Covariance of the calibration variable at the optimum (no damping).
    try:
        cov = system.covariance(lin, n_poses)
    except RuntimeError as exc:  # an indeterminant system: a gauge the data cannot fix
        raise EstimateUnreliable(
            "the factor graph is singular at the estimate: some parameters form a gauge the "
            "data cannot fix (for instance per-wheel arms with --marker-offset) "
            f"({gtsam_reason(exc)})") from None
    fit = Fit(
        p=opt.p, information=np.asarray(np.linalg.pinv(cov), dtype=np.float64),
        weighted_chi2=lin.weighted_chi2,
        dof=dof, run_chi2=lin.chi2_run,
        run_scale=schedule.run_scale, run_scores=lambda: system.run_scores_at(lin, runs),
        status=status, message=message, iterations=it, cost=lin.cost,
        outlier_fraction=lin.n_down / max(lin.n_factors, 1), covariance=cov,
        extra={"seconds_linearize": opt.t_lin, "seconds_solve": opt.t_solve,
               "noise": schedule.noise, "poses": opt.poses, "n_poses": n_poses,
               "n_factors": lin.n_factors,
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
