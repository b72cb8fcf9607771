"""Calibration from pose fixes, with and without a gyro, on simulated robots.

One *outcome* is one robot of the shared model (skews +-3 deg, radius and arm +-2 %,
:func:`sim.validation.shared_truth`) driven on the eight open runs of ``omnical plan --reference
fixes`` (:func:`sim.plan.open_line_runs`) with a 200 Hz gyro, measured only at the start and the
end of each run, and calibrated by :func:`calib.estimate.calibrate` (graph, shared) twice: from
the fixes alone and with the gyro (its scale error, delay and a bias per run estimated). For
each: the error against the truth, the reported standard deviation, the Cramer-Rao bound of
the same data and the run-to-run inflation. ``benchmarks/bench_fixes.py`` and
``notebooks/pose_fixes.ipynb`` summarise batches of them (:func:`summarise_fixes`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from calib.estimate import EstimationOptions, NoiseModel, calibrate, cramer_rao_bound
from calib.estimate.problem import as_fixes
from calib.robot import Robot
from calib.types import Array
from sim.kinematic import SlipSettings
from sim.plan import PlanNoise, ends_only, open_line_runs
from sim.sensors import GyroSettings, simulate_run
from sim.validation import shared_truth

__all__ = ["MODES", "NAMES", "FixOutcome", "fix_options", "fix_outcome", "summarise_fixes"]

#: The calibrations of each outcome, in order.
MODES = ("fixes", "fixes + gyro")
#: The shared model's parameters (skews in rad, lengths in m).
NAMES = ("skew_1", "skew_2", "skew_3", "radius", "arm")
#: The simulated gyro: 200 Hz, 0.002 rad/s per sample, a bias of 0.005 rad/s. The sensor
#: streams are independent, so the encoders and fixes are those of a run without the gyro.
GYRO = GyroSettings(bias_radps=0.005)


def fix_options(fix_mm: float = 2.0, fix_deg: float = 0.5
                ) -> tuple[PlanNoise, EstimationOptions, EstimationOptions]:
    """Simulator noise (fixes at ``fix_mm`` / ``fix_deg``, 1 % slip) and the estimation
    options without and with the gyro (noise levels as given)."""
    noise = PlanNoise(fix_sigma_pos_m=fix_mm * 1e-3, fix_sigma_yaw_deg=fix_deg)
    options = EstimationOptions(noise=NoiseModel(noise.fix_sigma_pos_m, noise.fix_sigma_yaw_deg,
                                                 noise.slip_sigma), estimate_noise=False)
    return noise, options, replace(options, gyro=True)


@dataclass(frozen=True)
class FixOutcome:
    """One robot's calibrations from fixes, per mode of :data:`MODES`.

    Attributes
    ----------
    seed : int
    reliable : tuple of bool
        Per mode, whether the calibration was judged reliable.
    error, std, bound, inflation : ndarray, shape (2, 5)
        Per mode and parameter of :data:`NAMES`: estimate minus truth and reported std (rad,
        m), the Cramer-Rao bound's std of the same data, the run-to-run std inflation.
    """

    seed: int
    reliable: tuple[bool, ...]
    error: Array
    std: Array
    bound: Array
    inflation: Array


def fix_outcome(seed: int, fix_mm: float = 2.0, fix_deg: float = 0.5,
                nominal: Robot | None = None) -> FixOutcome:
    """Simulate and calibrate one robot (module docstring); deterministic in ``seed``."""
    nominal = nominal or Robot.nominal_omr4()
    noise, plain, gyro = fix_options(fix_mm, fix_deg)
    rng = np.random.default_rng(seed)
    truth = shared_truth(nominal, rng)
    sensors = replace(noise.sensors("fixes", True), gyro=GYRO)
    logs, ends = [], []
    for r in open_line_runs(nominal):
        res = simulate_run(nominal, truth, r.trajectory, r.duration_s, rng, sensors,
                           SlipSettings(slip_sigma=noise.slip_sigma), name=r.name)
        logs.append(as_fixes(ends_only(res.log)))
        ends.append(res.truth_pose[[0, -1]])
    rows: list[tuple[bool, Array, Array, Array, Array]] = []
    for options in (plain, gyro):
        result = calibrate(logs, nominal, options, "graph")
        bound, _ = cramer_rao_bound(logs, truth, options, ends)
        sol = result.solution
        rows.append((result.reliable, sol.p[:5] - truth.params("shared"),
                     np.sqrt(np.diag(sol.covariance))[:5], np.sqrt(np.diag(bound))[:5],
                     np.asarray(sol.extra.get("std_inflation", np.ones(5)))[:5]))
    return FixOutcome(seed, tuple(r[0] for r in rows),
                      *(np.array([r[k] for r in rows]) for k in (1, 2, 3, 4)))


def summarise_fixes(outcomes: Sequence[FixOutcome]) -> dict[str, dict[str, Any]]:
    """Per mode: RMSE over the root-mean-square bound, RMS reported std over the RMSE, the
    coverage of the reported 95 % intervals, the share inflated, the reliable count, and the
    RMS reported std and bound (rad, m); plus ``std_ratio``: the gyro's RMS reported std and
    RMS bound over the fixes' alone."""
    out: dict[str, dict[str, Any]] = {}
    for m, mode in enumerate(MODES):
        err, std, bound, infl = (np.array([getattr(o, k)[m] for o in outcomes])
                                 for k in ("error", "std", "bound", "inflation"))
        rmse = np.sqrt(np.mean(err**2, axis=0))
        rms_std = np.sqrt(np.mean(std**2, axis=0))
        out[mode] = {
            "rmse_over_bound": rmse / np.sqrt(np.mean(bound**2, axis=0)),
            "reported_over_empirical": rms_std / rmse,
            "coverage": np.mean(np.abs(err / std) < 1.96, axis=0),
            "inflated": np.mean(infl > 1.0, axis=0),
            "reliable": int(sum(o.reliable[m] for o in outcomes)),
            "rms_std": rms_std,
            "rms_bound": np.sqrt(np.mean(bound**2, axis=0)),
        }
    out["std_ratio"] = {
        "gyro_over_fixes": out[MODES[1]]["rms_std"] / out[MODES[0]]["rms_std"],
        "bound_gyro_over_fixes": out[MODES[1]]["rms_bound"] / out[MODES[0]]["rms_bound"],
    }
    return out
