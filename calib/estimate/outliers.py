"""Which factors the robust loss set aside: slip bursts (odometry) and mocap glitches.

A factor counts as an outlier when its whitened residual norm exceeds the loss threshold.
Consecutive odometry outliers are merged into time spans, so that a slip burst reads as one
interval in the report.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from calib.estimate.problem import RunData
from calib.types import Array, BoolArray

#: How many spans and stamps per run the report lists (the counts are always complete).
MAX_LISTED = 20


def _spans(t0: Array, t1: Array, flag: BoolArray) -> list[list[float]]:
    spans: list[list[float]] = []
    idx = np.flatnonzero(flag)
    if idx.size == 0:
        return spans
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]])
    for a, b in zip(starts, ends, strict=True):
        spans.append([float(t0[a]), float(t1[b])])
    return spans


def outlier_report(
    runs: Sequence[RunData], odometry_norms: Sequence[Array], mocap_norms: Sequence[Array],
    k: float,
) -> dict[str, dict[str, Any]]:
    """Per run: odometry outlier spans (s) and mocap outlier stamps (s), with counts.

    Parameters
    ----------
    runs : sequence of RunData
    odometry_norms : sequence of ndarray, shape (M'_k - 1,)
        Whitened norm of each run's odometry factors (one per interval between consecutive pose
        variables, :attr:`RunData.pose_t`).
    mocap_norms : sequence of ndarray, shape (M'_k,)
        Whitened norm of each run's prior factors, one per pose variable; only those with a
        ground-truth prior (:attr:`RunData.prior`) count.
    k : float
        Robust loss threshold in sigmas.
    """
    out: dict[str, dict[str, Any]] = {}
    for run, on, mn in zip(runs, odometry_norms, mocap_norms, strict=True):
        odo = np.asarray(on) > k
        moc = np.asarray(mn)[run.prior] > k
        pose_t = run.pose_t
        spans = _spans(pose_t[:-1], pose_t[1:], odo)
        out[run.name] = {
            "odometry_outliers": int(odo.sum()),
            "odometry_spans_s": spans[:MAX_LISTED],
            "mocap_outliers": int(moc.sum()),
            "mocap_outlier_stamps_s": [float(t) for t in run.gt_t[moc][:MAX_LISTED]],
        }
    return out
