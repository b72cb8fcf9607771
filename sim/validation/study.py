"""The standard scenario (OMR IV, skews within +-3 deg, one radius and arm within +-2 %,
an exciting run, 100 Hz encoders and mocap, 1 % slip) and an error study over seeds; the
benchmarks, notebooks and tests use it so they all mean the same scenario."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from calib import kinematics
from calib.estimate import EstimationOptions, calibrate, cramer_rao_bound
from calib.robot import Robot
from calib.runlog import RunLog
from calib.types import (
    Array,
    EstimatorName,
)
from sim.kinematic import SlipSettings
from sim.sensors import SensorSettings, SimResult, simulate_run
from sim.trajectories import exciting
from sim.truth import draw_truth

#: From internal units (rad, m) to report units (deg, um, um) of the shared model.
REPORT_UNITS = np.array([np.degrees(1.0)] * 3 + [1e6, 1e6])
REPORT_NAMES = ("skew_1 deg", "skew_2 deg", "skew_3 deg", "r um", "L um")


def shared_truth(nominal: Robot, rng: np.random.Generator, skew_max_deg: float = 3.0,
                 frac: float = 0.02) -> Robot:
    """A true robot of the shared model: skews within +-skew_max_deg, one r and one L +-frac."""
    t = draw_truth(nominal, rng, skew_max_deg, frac, frac).robot.params("per-wheel")
    n = nominal.n_wheels
    return nominal.with_params("shared", np.r_[t[:n], t[n], t[2 * n]])


def standard_scenario(seed: int, duration_s: float = 120.0, slip_sigma: float = 0.01,
                      nominal: Robot | None = None) -> tuple[Robot, Robot, SimResult]:
    """``(nominal, truth, simulation)`` of the standard scenario for one seed."""
    nominal = nominal or Robot.nominal_omr4()
    rng = np.random.default_rng(seed)
    truth = shared_truth(nominal, rng)
    res = simulate_run(nominal, truth, exciting(rng, duration_s=duration_s), duration_s, rng,
                       SensorSettings(), SlipSettings(slip_sigma=slip_sigma))
    return nominal, truth, res


@dataclass(frozen=True)
class SeedOutcome:
    """One seed of an error study (internal units: rad, m)."""

    seed: int
    error: Array  # estimate - truth, shape (5,)
    reported_std: Array
    crb_std: Array
    seconds: float


def run_seed(seed: int, duration_s: float = 120.0,
             estimator: EstimatorName = "graph") -> SeedOutcome:
    """Simulate, calibrate and bound one seed of the standard scenario."""
    nominal, truth, res = standard_scenario(seed, duration_s)
    crb, _ = cramer_rao_bound([res.log], truth, EstimationOptions(), [res.truth_pose])
    t0 = time.perf_counter()
    result = calibrate([res.log], nominal, EstimationOptions(), estimator)
    dt = time.perf_counter() - t0
    sol = result.solution
    return SeedOutcome(seed, sol.p - truth.params("shared"), np.sqrt(np.diag(sol.covariance)),
                       np.sqrt(np.diag(crb)), dt)


def error_study(seeds: Iterable[int], duration_s: float = 120.0,
                estimator: EstimatorName = "graph",
                mapper: Callable[..., Iterable[Any]] = map) -> list[SeedOutcome]:
    """:func:`run_seed` over seeds; ``mapper`` may be an executor's ``map`` (or dask's)."""
    return list(mapper(partial(run_seed, duration_s=duration_s, estimator=estimator),
                       list(seeds)))


def summarise(outcomes: list[SeedOutcome]) -> dict[str, Array]:
    """The figures of an error study, in report units (deg, um, um).

    Returns
    -------
    dict
        ``rmse``, ``crb`` (mean CRB std), ``rmse_over_crb`` and ``reported_over_empirical``
        (mean reported std over the spread of the errors), each shape (5,);
        ``normalised_errors`` (error / reported std, shape (seeds, 5)); and
        ``mean_squared_normalised_error``, shape (): about 1 when the reported std is honest,
        4 when it is half what it should be.
    """
    err = np.array([o.error for o in outcomes]) * REPORT_UNITS
    rep = np.array([o.reported_std for o in outcomes]) * REPORT_UNITS
    crb = np.array([o.crb_std for o in outcomes]) * REPORT_UNITS
    rmse = np.sqrt(np.mean(err**2, axis=0))
    spread = np.std(err, axis=0, ddof=1) if len(outcomes) > 1 else np.full(5, np.nan)
    z = err / rep
    return {"rmse": rmse, "crb": crb.mean(axis=0), "rmse_over_crb": rmse / crb.mean(axis=0),
            "reported_over_empirical": rep.mean(axis=0) / spread,
            "normalised_errors": z, "mean_squared_normalised_error": np.asarray(np.mean(z**2))}


def naive_fit(log: RunLog, nominal: Robot) -> Array:
    """The one-off-script baseline: fit the shared model to the whole dead-reckoned path.

    Each run is dead-reckoned from its first mocap pose and the parameters are fitted to the
    position error at every mocap stamp. Under wheel slip its residuals are a random walk, so
    longer runs do not help it (``benchmarks/bench_slip.py``).

    Parameters
    ----------
    log : RunLog
    nominal : Robot
        The start and the fixed geometry (drive directions, signs, resolution).

    Returns
    -------
    ndarray, shape (5,)
        Shared-model parameters (rad, m).
    """
    inc = np.diff(log.ticks_at(log.gt_t), axis=0)

    def resid(p: Array) -> Array:
        rob = nominal.with_params("shared", p)
        est = kinematics.dead_reckon(rob.wheel_matrix(), inc, rob.ticks_per_rev,
                                     rob.encoder_sign, log.gt_pose[0])
        return (est[:, :2] - log.gt_pose[:, :2]).ravel()

    p0 = nominal.params("shared")
    scale = np.concatenate([np.ones(nominal.n_wheels), [nominal.radius[0], nominal.arm[0]]])
    return np.asarray(least_squares(resid, p0, x_scale=scale).x, dtype=np.float64)
