"""Consistency across runs: down-weighting odd runs, and honest covariance from their scatter.

Both checks treat each run as an independent experiment. :func:`run_scales` down-weights a run
whose residuals are far larger than the median run's; :func:`cluster_inflation` compares the
run-to-run scatter of the calibration scores with what the noise model predicts and inflates the
standard deviations where the runs disagree more (time-correlated slip, synchronisation and
other errors a white-noise model does not have).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from calib.estimate.distributions import chi2_ppf, f_ppf
from calib.types import Array

#: Fewest runs for the run-to-run (cluster) covariance check; fewer give too noisy a scatter.
MIN_CLUSTER_RUNS = 8


#: Level of the test that a run's chi^2 exceeds what the median run's noise scale allows
#: (:func:`run_scales` with degrees of freedom).
RUN_TEST_LEVEL = 0.999


def run_scales(chi2: Sequence[float], ratio: float, dof: Sequence[float] | None = None,
               level: float = RUN_TEST_LEVEL) -> Array:
    """The per-run consistency check: covariance scale of each run, shape (runs,).

    A run whose residual chi^2 per degree of freedom exceeds ``ratio`` times the median of all
    runs is down-weighted by its excess (scale ``chi2 / median``); the others keep 1. With a
    single run nothing can be compared and every scale is 1.

    With ``dof`` (each run's degrees of freedom) a run must also fail the F test that its noise
    scale is that of the other runs pooled: ``chi2 / pooled_others > F(dof, dof_others)`` at
    ``level``. For runs of thousands of degrees of freedom (mocap) the quantile is within 10 %
    of 1 and ``ratio`` decides; for pose fixes (3 a run) ``ratio`` alone down-weighted a run
    of 26 % of simulated calibrations of 8 runs by chance (a chi^2 of 3 degrees of freedom
    is often 4 times the median of eight), and a chi^2 test against the median scale of 7.5 %
    (that median is itself noisy); the F test against the pooled others, at the level's rate.

    Parameters
    ----------
    chi2 : sequence of float
        Per run, the residual chi^2 per degree of freedom (or per residual, without ``dof``).
    ratio : float
        The excess over the median that makes a run odd.
    dof : sequence of float, optional
        Per run, the degrees of freedom ``chi2`` is per.
    level : float
        Level of the F test.
    """
    chi = np.asarray(chi2, dtype=float)
    if chi.size < 2:
        return np.ones(chi.size)
    med = max(float(np.median(chi)), 1e-12)
    odd = chi > ratio * med
    if dof is not None:
        d = np.maximum(np.asarray(dof, dtype=float), 1.0)
        total = chi * d
        d_others = np.maximum(d.sum() - d, 1.0)
        others = np.maximum((total.sum() - total) / d_others, 1e-300)
        odd &= chi / others > f_ppf(level, d, d_others)
    return np.where(odd, chi / med, 1.0)


#: Level of the test that the run-to-run scatter exceeds the noise model's before it inflates.
CLUSTER_TEST_LEVEL = 0.99


def cluster_threshold(clusters: int, level: float = CLUSTER_TEST_LEVEL) -> float:
    """Variance ratio above which :func:`cluster_inflation` inflates: ``chi2_{R-1}(level)/(R-1)``.

    Under the noise model a parameter's sandwich-to-model variance ratio over ``R`` clusters is
    about ``chi2_{R-1} / (R-1)``: with 8 runs it exceeds 1 half of the time by chance (up to
    2.6 at the 0.99 level), so ``max(1, ratio)`` alone would inflate honest standard deviations
    by 10-40 % on low-dof runs such as pose fixes.
    """
    dof = max(clusters - 1, 1)
    return float(chi2_ppf(level, dof) / dof)


def cluster_inflation(infos: Array, scores: Array, cov: Array,
                      level: float = CLUSTER_TEST_LEVEL) -> Array:
    """Per-parameter std inflation (>= 1) from the run-to-run scatter of the scores.

    The cluster-robust ("sandwich") covariance ``I^-1 (R/(R-1) sum_r g_r g_r^T) I^-1`` treats
    runs (or time blocks) as independent clusters; where they disagree more than the noise model
    says (as on real robots, whose errors are time-correlated), it exceeds the model covariance
    ``cov``. A parameter is inflated only where its variance ratio passes the test of
    :func:`cluster_threshold` (the scatter is then significantly beyond the model), and then by
    the whole ratio: ``sqrt(ratio)`` if ``ratio > threshold`` else 1, shape (P,).
    """
    r = scores.shape[0]
    info = infos.sum(axis=0)
    inv = np.linalg.pinv(info)
    meat = (r / (r - 1)) * np.einsum("rp,rq->pq", scores, scores)
    sandwich = inv @ meat @ inv
    ratio = np.diag(sandwich) / np.maximum(np.diag(cov), 1e-300)
    return np.where(ratio > cluster_threshold(r, level), np.sqrt(np.maximum(ratio, 1.0)), 1.0)
