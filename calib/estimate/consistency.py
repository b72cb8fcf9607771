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

from calib._typing import Array

#: Fewest runs for the run-to-run (cluster) covariance check; fewer give too noisy a scatter.
MIN_CLUSTER_RUNS = 8


def run_scales(chi2: Sequence[float], ratio: float) -> Array:
    """The per-run consistency check: covariance scale of each run, shape (runs,).

    A run whose residual chi^2 per degree of freedom exceeds ``ratio`` times the median of all
    runs is down-weighted by its excess (scale ``chi2 / median``); the others keep 1. With a
    single run nothing can be compared and every scale is 1.
    """
    chi = np.asarray(chi2, dtype=float)
    if chi.size < 2:
        return np.ones(chi.size)
    med = max(float(np.median(chi)), 1e-12)
    return np.where(chi > ratio * med, chi / med, 1.0)


def cluster_inflation(infos: Array, scores: Array, cov: Array) -> Array:
    """Per-parameter std inflation (>= 1) from the run-to-run scatter of the scores.

    The cluster-robust ("sandwich") covariance ``I^-1 (R/(R-1) sum_r g_r g_r^T) I^-1`` treats
    runs as independent clusters; where the runs disagree more than the noise model says (as on
    real robots, whose errors are time-correlated), it exceeds the model covariance ``cov``.
    Returns ``sqrt(max(1, diag(sandwich) / diag(cov)))``, shape (P,).
    """
    r = scores.shape[0]
    info = infos.sum(axis=0)
    inv = np.linalg.pinv(info)
    meat = (r / (r - 1)) * np.einsum("rp,rq->pq", scores, scores)
    sandwich = inv @ meat @ inv
    return np.sqrt(np.maximum(1.0, np.diag(sandwich) / np.maximum(np.diag(cov), 1e-300)))
