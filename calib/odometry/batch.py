"""The batched path: the same filter over R runs at once, in numpy, for validation batches.

One loop over encoder intervals, every run in parallel: the equations of
:mod:`calib.odometry.model` on arrays with a leading run axis. It agrees with the filterpy path
(:func:`calib.odometry.node.run_odometry`) to rounding on the same inputs
(``tests/test_odometry_batch.py`` checks 1e-9). A measurement row that an interval lacks (a gyro
without samples in it, every row of a gap, every row after a shorter run has ended) gets
``H = 0``, innovation 0 and variance 1, which makes the update exactly a no-op for it; runs that
have ended keep their last state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calib.errors import InputError
from calib.odometry import model
from calib.odometry.ekf import OdometryConfig
from calib.odometry.runs import (
    Intervals,
    OdometryRun,
    OdometrySummary,
    group_gyro_events,
    group_slip_events,
    path_length,
    prepare_intervals,
)
from calib.odometry.track import OdometryTrack
from calib.runlog import RunLog
from calib.types import Array, BoolArray, IntArray

__all__ = ["BatchResult", "filter_batch", "run_batch"]


@dataclass(frozen=True)
class BatchResult:
    """Filtered runs, padded to the longest (entries past a run's length repeat its last one).

    Attributes
    ----------
    t : ndarray, shape (R, N)
        Encoder stamps, s.
    length : ndarray of int, shape (R,)
        Encoder samples of each run.
    pose, twist : ndarray, shape (R, N, 3)
    pose_cov, twist_cov : ndarray, shape (R, N, 3, 3)
    gated : ndarray of bool, shape (R, N - 1, n)
        Wheels down-weighted by the slip gate in each interval.
    d2 : ndarray, shape (R, N - 1, n)
        Their gate statistics (0 where not tested).
    gyro_gated : ndarray of bool, shape (R, N - 1)
        Intervals whose gyro reading the gate down-weighted.
    gyro_d2 : ndarray, shape (R, N - 1)
        Its gate statistics (0 where not tested).
    """

    t: Array
    length: IntArray
    pose: Array
    twist: Array
    pose_cov: Array
    twist_cov: Array
    gated: BoolArray
    d2: Array
    gyro_gated: BoolArray
    gyro_d2: Array


def _pad(intervals: Sequence[Intervals], n_wheels: int
         ) -> tuple[IntArray, Array, Array, Array, Array, Array, BoolArray]:
    r = len(intervals)
    lengths = np.array([iv.t.size for iv in intervals], dtype=np.int64)
    n = int(lengths.max())
    t = np.zeros((r, n))
    dt = np.ones((r, n - 1))
    dphi = np.zeros((r, n - 1, n_wheels))
    gmean = np.zeros((r, n - 1))
    gspace = np.zeros((r, n - 1))
    gap = np.zeros((r, n - 1), dtype=bool)
    for i, iv in enumerate(intervals):
        m = iv.t.size
        t[i, :m], t[i, m:] = iv.t, iv.t[-1]
        dt[i, : m - 1] = iv.dt
        dphi[i, : m - 1] = iv.dphi
        gmean[i, : m - 1] = iv.gyro_mean
        gspace[i, : m - 1] = iv.gyro_spacing
        gap[i, : m - 1] = iv.gap
    return lengths, t, dt, dphi, gmean, gspace, gap


def _propagate(p: Array, f_pose: Array, q: Array, lay: model.StateLayout) -> Array:
    """``F P F^T + Q`` for the prediction's Jacobian, using its structure.

    ``F`` is the identity except for the pose rows (``f_pose``, shape (R, 3, ns)) and the
    quantisation shift (``e_prev <- e_cur``, ``e_cur <- 0``); consider entries are constant.

    Parameters
    ----------
    p : ndarray, shape (R, D, D)
    f_pose : ndarray, shape (R, 3, ns)
    q : ndarray, shape (R, ns, ns)
    lay : StateLayout

    Returns
    -------
    ndarray, shape (R, D, D)
        Symmetrised.
    """
    ne = lay.n_est
    ep, ec = lay.e_prev, lay.e_cur
    out = p.copy()
    out[:, model.POSE, :] = f_pose @ p[:, :ne, :]  # rows: F P
    out[:, ep, :] = p[:, ec, :]
    out[:, ec, :] = 0.0
    out[:, :, model.POSE] = out[:, :, :ne] @ np.swapaxes(f_pose, -1, -2)  # columns: (F P) F^T
    out[:, :, ep] = out[:, :, ec]
    out[:, :, ec] = 0.0
    out[:, :ne, :ne] += q
    return 0.5 * (out + np.swapaxes(out, -1, -2))


def _same_structure(configs: Sequence[OdometryConfig]) -> OdometryConfig:
    """The first configuration, after checking that all differ in the robot geometry only."""
    ref = configs[0]

    def key(c: OdometryConfig) -> tuple[object, ...]:
        return (c.n_wheels, c.layout, c.model, c.robot.ticks_per_rev, c.slip_sigma,
                c.slip_tau_s, c.wheel_walk, c.accel_sigma, c.gyro, c.gate, c.gate_prob,
                c.max_interval_s,
                c.initial_pose_sigma, c.initial_twist_sigma)

    for c in configs[1:]:
        if key(c) != key(ref):
            raise InputError("batched runs must share every configuration setting but the "
                             "robot's geometry and parameter covariance")
    return ref


def filter_batch(intervals: Sequence[Intervals],
                 config: OdometryConfig | Sequence[OdometryConfig],
                 start_poses: ArrayLike | None = None) -> BatchResult:
    """Run the odometry filter over several runs at once.

    Parameters
    ----------
    intervals : sequence of Intervals
        Per-run inputs from :func:`calib.odometry.runs.prepare_intervals`.
    config : OdometryConfig or sequence of OdometryConfig
        One configuration for every run, or one per run; these may differ in the robot's
        geometry and parameter covariance only (same noise, gyro, model and resolution).
    start_poses : array_like, shape (R, 3), optional
        Pose of each run's first encoder sample; the identity by default.

    Returns
    -------
    BatchResult
    """
    if len(intervals) == 0:
        raise InputError("filter_batch needs at least one run")
    configs = [config] * len(intervals) if isinstance(config, OdometryConfig) else list(config)
    if len(configs) != len(intervals):
        raise InputError(f"filter_batch got {len(configs)} configurations for "
                         f"{len(intervals)} runs")
    cfg = _same_structure(configs)
    n = cfg.n_wheels
    for iv in intervals:
        if iv.dphi.shape[1:] != (n,):
            raise InputError(f"runs must have {n} wheels, got increments of shape "
                             f"{iv.dphi.shape}")
    lengths, t, dt, dphi, gmean, gspace, gap = _pad(intervals, n)
    r_runs, n_max = t.shape
    starts = np.zeros((r_runs, 3)) if start_poses is None else np.asarray(start_poses, float)
    if starts.shape != (r_runs, 3):
        raise InputError(f"start_poses must have shape ({r_runs}, 3), got {starts.shape}")
    ne, d = cfg.n_est, cfg.dim
    x = np.empty((r_runs, d))
    p = np.empty((r_runs, d, d))
    for i, c in enumerate(configs):
        x[i], p[i] = c.initial_state(starts[i])
    if isinstance(config, OdometryConfig):
        w, dw = config.w_matrix, config.dw_dp
    else:
        w = np.stack([c.w_matrix for c in configs])
        dws = [c.dw_dp for c in configs]
        dw = None if dws[0] is None else np.stack([a for a in dws if a is not None])
    config = cfg
    has_gyro = config.gyro is not None
    m = n + (1 if has_gyro else 0)
    lay = config.layout
    accel_var, bias_rate, quant_var = config.accel_var, config.bias_var_rate, config.quant_var
    thr = config.gate_threshold
    diag_m = np.arange(m)
    out_pose = np.empty((r_runs, n_max, 3))
    out_twist = np.empty((r_runs, n_max, 3))
    out_pcov = np.empty((r_runs, n_max, 3, 3))
    out_tcov = np.empty((r_runs, n_max, 3, 3))
    gated_all = np.zeros((r_runs, max(n_max - 1, 0), n), dtype=bool)
    d2_all = np.zeros((r_runs, max(n_max - 1, 0), n))
    gyro_gated_all = np.zeros((r_runs, max(n_max - 1, 0)), dtype=bool)
    gyro_d2_all = np.zeros((r_runs, max(n_max - 1, 0)))

    def record(k: int) -> None:
        out_pose[:, k] = x[:, model.POSE]
        out_twist[:, k] = x[:, model.TWIST]
        out_pcov[:, k] = p[:, model.POSE, model.POSE]
        out_tcov[:, k] = p[:, model.TWIST, model.TWIST]

    record(0)
    for k in range(n_max - 1):
        active = k < lengths - 1
        dtk = dt[:, k]
        new, f, q = model.predict_model(x[:, :ne], dtk, lay, accel_var, bias_rate, quant_var)
        xp = x.copy()
        xp[:, :ne] = new
        pp = _propagate(p, f[:, model.POSE, :], q, lay)
        h, hs, hp = model.measurement_model(xp[:, :ne], dtk, lay, w, dw)
        z = dphi[:, k] if not has_gyro else np.concatenate([dphi[:, k], gmean[:, k, None]], 1)
        rv = config.measurement_noise(dphi[:, k], dtk, gspace[:, k])
        use = active & ~gap[:, k]
        valid = np.repeat(use[:, None], m, axis=1)
        if has_gyro:
            valid[:, n] &= gspace[:, k] > 0
        hfull = np.zeros((r_runs, m, d))
        hfull[:, :, :ne] = hs
        if hp is not None:
            hfull[:, :, ne:] = hp
        hfull *= valid[:, :, None]
        y = np.where(valid, z - h, 0.0)
        rv = np.where(valid, rv, 1.0)
        pht = pp @ np.swapaxes(hfull, -1, -2)
        s = hfull @ pht
        s[:, diag_m, diag_m] += rv
        if config.gating and has_gyro:
            test = valid[:, n]
            if np.any(test):
                _, sg, gated, d2 = model.gate_measurements(y, s, rv, thr)
                s = np.where(test[:, None, None], sg, s)
                gated_all[:, k] = gated[:, :n] & test[:, None]
                d2_all[:, k] = np.where(test[:, None], d2[:, :n], 0.0)
                gyro_gated_all[:, k] = gated[:, n] & test
                gyro_d2_all[:, k] = np.where(test, d2[:, n], 0.0)
        xu, pu, _ = model.schmidt_joseph_update(xp, pp, pht, s, y, ne)
        if active.all():
            x, p = xu, pu
        else:
            x = np.where(active[:, None], xu, x)
            p = np.where(active[:, None, None], pu, p)
        record(k + 1)
    return BatchResult(t, lengths, out_pose, out_twist, out_pcov, out_tcov, gated_all, d2_all,
                       gyro_gated_all, gyro_d2_all)


def run_batch(logs: Sequence[RunLog], config: OdometryConfig | Sequence[OdometryConfig],
              start_poses: ArrayLike | None = None) -> list[OdometryRun]:
    """The batched path over whole logs: one :class:`OdometryRun` per log.

    Parameters
    ----------
    logs : sequence of RunLog
    config : OdometryConfig or sequence of OdometryConfig
        As for :func:`filter_batch`.
    start_poses : array_like, shape (R, 3), optional

    Returns
    -------
    list of OdometryRun
        Tracks as :func:`calib.odometry.node.run_odometry` gives them; the summaries count
        what a node replaying each log in stamp order would count.
    """
    configs = [config] * len(logs) if isinstance(config, OdometryConfig) else list(config)
    ivs = [prepare_intervals(log, c) for log, c in zip(logs, configs, strict=True)]
    res = filter_batch(ivs, configs if len(set(map(id, configs))) > 1 else configs[0],
                       start_poses)
    config = configs[0]
    out = []
    names = config.robot.wheel_names
    for i, iv in enumerate(ivs):
        m = int(res.length[i])
        pose = res.pose[i, :m]
        track = OdometryTrack(res.t[i, :m], pose, res.twist[i, :m], res.pose_cov[i, :m],
                              res.twist_cov[i, :m])
        kk, ww = np.nonzero(res.gated[i, : m - 1])
        events = group_slip_events(kk, ww, iv.t[kk], iv.t[kk + 1], res.d2[i, kk, ww], names)
        kg = np.flatnonzero(res.gyro_gated[i, : m - 1])
        gyro_events = group_gyro_events(kg, iv.t[kg], iv.t[kg + 1], res.gyro_d2[i, kg])
        gyro_used = config.gyro is not None and iv.gyro_total > 0
        summary = OdometrySummary(
            messages=m + (iv.gyro_total if gyro_used else 0),
            encoder=m,
            gyro=iv.gyro_total if gyro_used else 0,
            gyro_unused=(iv.gyro_unused + int(iv.gyro_count[iv.gap].sum())) if gyro_used else 0,
            gaps=int(np.count_nonzero(iv.gap)),
            gated_samples=int(kk.size),
            slip_events=events,
            gyro_gated_samples=int(kg.size),
            gyro_events=gyro_events,
            distance_m=path_length(pose),
        )
        out.append(OdometryRun(track, summary))
    return out
