"""What a back end returns, and the one finishing step all back ends share.

A back end optimises and hands its optimum over as a :class:`Fit`; :func:`finish` turns it into
the :class:`Solution`: the variance factor, the covariance scaled by it, the run-to-run
(cluster) inflation when there are enough runs, and the per-run summaries.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calib.estimate.consistency import MIN_CLUSTER_RUNS, cluster_inflation
from calib.estimate.problem import RunData
from calib.types import Array

__all__ = ["Fit", "Solution", "finish"]


@dataclass(frozen=True)
class Solution:
    """A back end's result, in the style of scipy's ``OptimizeResult``.

    Attributes
    ----------
    p : ndarray, shape (P,)
        Estimated full vector (model parameters, marker, clock offsets).
    covariance : ndarray, shape (P, P)
        Its covariance: the noise model's, times ``variance_factor`` when that exceeds 1, times
        the run-to-run inflation (``extra["std_inflation"]``) on both sides.
    information : ndarray, shape (P, P)
        Fisher information of ``p`` with the poses marginalised (unscaled).
    success : bool
    status : str
        ``converged``, ``max-iterations`` or ``failed``.
    message : str
    iterations : int
        Trial steps of the optimiser (solves of the damped linearised system, accepted or
        not), over all passes and loss phases (:class:`calib.estimate.options.SolverParams`).
    cost : float
        Final robust cost (half the sum of squared whitened residuals for inliers).
    variance_factor : float
        Robustly weighted residual chi^2 per degree of freedom; about 1 when the noise model
        fits.
    run_chi2 : dict
        Per run chi^2 per residual (the figure the run consistency check compares).
    downweighted_runs : tuple of str
        Runs the consistency check down-weighted.
    outlier_fraction : float
        Fraction of factors (``lsq``, ``windowed``: residual components) the robust loss
        down-weighted.
    extra : dict
        ``seconds`` and ``std_inflation`` (shape (P,)) from every back end; back-end specific
        figures besides (timings, poses, outlier report).
    """

    p: Array
    covariance: Array
    information: Array
    success: bool
    status: str
    message: str
    iterations: int
    cost: float
    variance_factor: float
    run_chi2: dict[str, float]
    downweighted_runs: tuple[str, ...] = ()
    outlier_fraction: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Fit:
    """A back end's optimum, before :func:`finish` turns it into a :class:`Solution`.

    Attributes
    ----------
    p : ndarray, shape (P,)
    information : ndarray, shape (P, P)
        Gauss-Newton information of ``p`` at the optimum, poses marginalised, with the robust
        weights and run scales of the final linearisation; not scaled by the variance factor.
    weighted_chi2 : float
        Sum over residuals of robust weight times squared whitened residual.
    dof : int
        Residuals minus unknowns (poses included).
    run_chi2 : sequence of float
        Per run chi^2 per residual.
    run_scale : ndarray, shape (R,)
        Covariance scale the consistency check gave each run (1 = not down-weighted).
    run_scores : callable
        ``() -> (infos (R, P, P), scores (R, P))``: each run's information and score of ``p``
        with that run's poses eliminated; called only with ``MIN_CLUSTER_RUNS`` runs or more.
    status : str
        ``converged``, ``max-iterations`` or ``failed``.
    message : str
    iterations : int
        See :attr:`Solution.iterations`.
    cost : float
    outlier_fraction : float
    covariance : ndarray, shape (P, P), optional
        The unscaled covariance when the back end has it directly (``graph``, from
        ``gtsam.Marginals``); else the pseudo-inverse of ``information``.
    extra : dict
    """

    p: Array
    information: Array
    weighted_chi2: float
    dof: int
    run_chi2: Sequence[float]
    run_scale: Array
    run_scores: Callable[[], tuple[Array, Array]]
    status: str
    message: str
    iterations: int
    cost: float
    outlier_fraction: float
    covariance: Array | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def finish(name: str, fit: Fit, runs: Sequence[RunData], t_start: float,
           log: Callable[[str], None] = lambda m: None) -> Solution:
    """The finishing step of every back end: honest covariance and the :class:`Solution`.

    The variance factor is ``weighted_chi2 / dof``; the covariance is multiplied by it when it
    exceeds 1 (the noise model was too optimistic; never shrunk below the model). With
    ``MIN_CLUSTER_RUNS`` runs or more, the run-to-run check
    (:func:`calib.estimate.consistency.cluster_inflation`) inflates the standard deviations
    where the runs disagree beyond that.

    Parameters
    ----------
    name : str
        The back end's name (for the progress line).
    fit : Fit
    runs : sequence of RunData
    t_start : float
        ``time.perf_counter()`` when the back end started (for ``extra["seconds"]``).
    log : callable
        Receives progress lines.
    """
    vf = float(fit.weighted_chi2 / max(fit.dof, 1))
    cov = fit.covariance if fit.covariance is not None else np.linalg.pinv(fit.information)
    cov = np.asarray(cov, dtype=np.float64) * max(vf, 1.0)
    inflation = np.ones(fit.p.size)
    if len(runs) >= MIN_CLUSTER_RUNS:
        infos, scores = fit.run_scores()
        inflation = cluster_inflation(infos, scores, cov)
        cov = cov * np.outer(inflation, inflation)
        if np.any(inflation > 1.0):
            log(f"{name}: runs disagree beyond the noise model; std inflated by up to "
                f"{inflation.max():.1f}x")
    chi = {r.name: float(c) for r, c in zip(runs, fit.run_chi2, strict=True)}
    down = tuple(r.name for r, s in zip(runs, fit.run_scale, strict=True) if s > 1.0)
    extra = {**fit.extra, "std_inflation": inflation, "seconds": time.perf_counter() - t_start}
    return Solution(
        p=np.asarray(fit.p, dtype=np.float64).copy(), covariance=cov,
        information=np.asarray(fit.information, dtype=np.float64),
        success=fit.status == "converged", status=fit.status, message=fit.message,
        iterations=fit.iterations, cost=float(fit.cost), variance_factor=vf, run_chi2=chi,
        downweighted_runs=down, outlier_fraction=float(fit.outlier_fraction), extra=extra,
    )
