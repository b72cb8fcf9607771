"""``calibrate``: runs and a nominal robot in, a calibration with honest uncertainty out.

Pipeline: prepare the runs (:mod:`calib.estimate.problem`), the linear initialiser
(:mod:`calib.estimate.initial`), one back end of :data:`calib.estimate.backends.BACKENDS` from
that start, then the identifiability analysis at the estimate. :func:`cramer_rao_bound`
evaluates the graph's information at the true values of a scenario.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from calib._typing import Array, EstimatorName
from calib.errors import EstimateUnreliable, EstimationError, InputError
from calib.estimate.backends import BACKENDS, ESTIMATORS
from calib.estimate.graph import marginal_covariance
from calib.estimate.identifiability import Identifiability, analyse, motion_summary
from calib.estimate.initial import geometry_from_forward, linear_forward_matrix
from calib.estimate.options import EstimationOptions
from calib.estimate.problem import Layout, RunData, prepare_runs
from calib.estimate.solution import Solution
from calib.estimate.variance import estimate_noise
from calib.robot import Calibration, MocapExtrinsic, NoiseRecord, Robot
from calib.runlog import RunLog

__all__ = ["ESTIMATORS", "CalibrationResult", "calibrate", "cramer_rao_bound", "initial_guess"]


@dataclass(frozen=True)
class CalibrationResult:
    """Everything a calibration produced.

    Attributes
    ----------
    calibration : Calibration
        The file content (robot with fitted values, std, covariance, fit summary).
    solution : Solution
        The back end's result (full vector, covariance, convergence).
    initial : Robot
        The linear initialiser's robot.
    identifiability : Identifiability
    layout : Layout
    runs : list of RunData
    """

    calibration: Calibration
    solution: Solution
    initial: Robot
    identifiability: Identifiability
    layout: Layout
    runs: list[RunData]

    @property
    def reliable(self) -> bool:
        """Converged and identifiable."""
        return self.solution.success and self.identifiability.reliable

    @property
    def messages(self) -> list[str]:
        """Why the estimate is unreliable (empty when it is fine)."""
        out = list(self.identifiability.reasons) + list(self.identifiability.weak_directions)
        if not self.solution.success:
            out.insert(0, f"the estimator did not converge: {self.solution.message}")
        return out


#: Least total turn (rad) and travel (m) of the ground truth a calibration log needs.
MIN_ROTATION_RAD = np.pi / 2
MIN_TRAVEL_M = 0.5


def _check_excitation(runs: Sequence[RunData]) -> None:
    """Refuse logs that cannot determine the model, before any fit (exit code 1)."""
    m = motion_summary(runs)
    if m["rotation_rad"] < MIN_ROTATION_RAD:
        raise EstimateUnreliable(
            "this log has too little rotation to separate L from the skews (total turn "
            f"{np.degrees(m['rotation_rad']):.1f} deg, at least "
            f"{np.degrees(MIN_ROTATION_RAD):.0f} deg needed): add turns to the motion")
    if m["translation_m"] < MIN_TRAVEL_M:
        raise EstimateUnreliable(
            "this log is (nearly) pure rotation: it fixes only L / r, not r and L apart "
            f"(total travel {m['translation_m']:.2f} m, at least {MIN_TRAVEL_M} m needed): "
            "add translation")


def initial_guess(runs: Sequence[RunData], layout: Layout, robot: Robot,
                  window_s: float = 0.5) -> Array:
    """The linear initialiser's full vector, shape (P,) (marker and clock offsets start at 0).

    Parameters
    ----------
    runs : sequence of RunData
    layout : Layout
    robot : Robot
        Nominal robot (its drive directions name the wheels).
    window_s : float
        Window length of the linear fit, s.
    """
    fmat = linear_forward_matrix(runs, window_s)
    alpha, radius, arm = geometry_from_forward(fmat, robot.beta)
    p = np.zeros(layout.size)
    p[: layout.n_model] = layout.model.reduce(alpha, radius, arm)
    return p


def _to_calibration(robot: Robot, layout: Layout, sol: Solution, estimator: EstimatorName,
                    runs: Sequence[RunData], ident: Identifiability) -> Calibration:
    model = layout.model
    p = sol.p
    fitted = robot.with_params(model, p[: layout.n_model])
    # Covariance in report units (skews in deg, lengths in m), model block then extras.
    scale = np.concatenate([model.display_scale(), np.ones(layout.size - layout.n_model)])
    cov = sol.covariance * np.outer(scale, scale)
    std_q = np.sqrt(np.maximum(np.diag(model.expansion @ sol.covariance[: layout.n_model,
                                                                       : layout.n_model]
                                       @ model.expansion.T), 0.0))
    n = robot.n_wheels
    std = tuple({"radius_m": float(std_q[n + i]), "arm_m": float(std_q[2 * n + i]),
                 "skew_deg": float(np.degrees(std_q[i]))} for i in range(n))
    marker = layout.marker_xy(p)
    ext = MocapExtrinsic(float(marker[0]), float(marker[1]), 0.0, layout.marker)
    motion = motion_summary(runs)
    fit: dict[str, Any] = {
        "estimator": estimator,
        "runs": len(runs),
        "samples": int(sum(r.gt_t.size for r in runs)),
        "duration_s": motion["duration_s"],
        "converged": sol.success,
        "status": sol.status,
        "message": sol.message,
        "iterations": sol.iterations,
        "cost": sol.cost,
        "variance_factor": sol.variance_factor,
        "condition_number": ident.condition,
        "identifiable": ident.reliable,
        "weak_directions": list(ident.weak_directions),
        "notes": list(ident.notes),
        "downweighted_runs": list(sol.downweighted_runs),
        "outlier_fraction": sol.outlier_fraction,
    }
    if "std_inflation" in sol.extra:
        fit["std_inflation"] = dict(zip(layout.names, map(float, sol.extra["std_inflation"]),
                                        strict=True))
    if "outliers" in sol.extra:
        fit["outliers"] = sol.extra["outliers"]
    if layout.clock_runs:
        fit["clock_offsets_s"] = {r.name: layout.clock(p, k) for k, r in enumerate(runs)}
    return Calibration(fitted, model.name, std, layout.names, cov, ext, fit)


def _noise_record(runs: Sequence[RunData], layout: Layout, sol: Solution, robot: Robot,
                  options: EstimationOptions, log: Callable[[str], None]) -> NoiseRecord:
    """The file's ``noise`` section: estimated by variance components, else the options'."""
    given = options.noise
    if options.estimate_noise:
        try:
            est = estimate_noise(runs, layout, sol.p, robot.beta, given)
        except EstimationError as exc:
            log(f"noise: not estimated ({exc}); the section keeps the assumed levels")
        else:
            n = est.noise
            log(f"noise: slip {n.slip_sigma:.4g} per {n.slip_tau_s * 1e3:g} ms, mocap "
                f"{n.sigma_pos_m * 1e3:.3g} mm / {n.sigma_yaw_deg:.3g} deg (variance "
                f"components, {est.iterations} iterations)")
            return NoiseRecord(n.slip_sigma, n.sigma_pos_m * 1e3, n.sigma_yaw_deg, True)
    return NoiseRecord(given.slip_sigma, given.sigma_pos_m * 1e3, given.sigma_yaw_deg, False)


def calibrate(
    logs: Sequence[RunLog], robot: Robot, options: EstimationOptions | None = None,
    estimator: EstimatorName = "graph", log: Callable[[str], None] = lambda m: None,
) -> CalibrationResult:
    """Estimate the robot's skews, radii and arms from logged runs with ground truth.

    Parameters
    ----------
    logs : sequence of RunLog
        Runs with encoder ticks and ground-truth poses, wheels in the robot's order.
    robot : Robot
        Nominal robot (drive directions, encoder signs, ticks per revolution).
    options : EstimationOptions, optional
    estimator : {"graph", "lsq", "windowed"}
        The back end (:data:`calib.estimate.backends.BACKENDS`). ``windowed`` fixes the poses
        to the mocap and fits relative poses over windows of ``options.window_s``: less
        efficient on clean data, more robust to unmodelled, time-correlated errors of real
        robots.
    log : callable
        Receives progress lines.

    Returns
    -------
    CalibrationResult
        Check :attr:`CalibrationResult.reliable` before trusting the numbers.

    Raises
    ------
    InputError
        For an unknown estimator.
    EstimationError
        For runs this robot or the estimators cannot work on (wheel count, no ground truth, no
        overlap, a flipped encoder sign).
    EstimateUnreliable
        For runs too short or too poorly excited to determine the model.
    """
    options = options or EstimationOptions()
    if estimator not in BACKENDS:
        raise InputError(f"unknown estimator {estimator!r}: expected one of {ESTIMATORS}")
    for r in logs:
        if r.n_wheels != robot.n_wheels:
            raise EstimationError(
                f"{r.source}: run {r.name!r} has {r.n_wheels} wheels, the robot {robot.n_wheels}"
            )
    runs, layout = prepare_runs(logs, robot, options)
    log(f"calibrate: {len(runs)} runs, {sum(r.gt_t.size for r in runs)} ground-truth samples, "
        f"model {layout.model.name}, estimator {estimator}")
    _check_excitation(runs)
    p0 = initial_guess(runs, layout, robot, options.window_s)
    initial = robot.with_params(layout.model, p0[: layout.n_model])
    sol = BACKENDS[estimator](runs, layout, p0, robot.beta, options, log)
    ident = analyse(sol.information, layout, sol.p, runs)
    cal = _to_calibration(robot, layout, sol, estimator, runs, ident)
    cal = replace(cal, noise=_noise_record(runs, layout, sol, robot, options, log))
    return CalibrationResult(cal, sol, initial, ident, layout, runs)


def cramer_rao_bound(
    logs: Sequence[RunLog], truth: Robot, options: EstimationOptions | None = None,
    true_poses: Sequence[Array] | None = None,
) -> tuple[Array, tuple[str, ...]]:
    """Cramer-Rao bound of the calibration for a scenario, at the true parameters.

    The factor graph's information (poses marginalised) is evaluated at the truth: the true
    robot's parameters and, if given, the true poses at the mocap stamps (else the logged ones).

    Parameters
    ----------
    logs : sequence of RunLog
        The scenario's runs (their ticks and stamps set the linearisation point).
    truth : Robot
        The true robot.
    options : EstimationOptions, optional
        Model and noise model; ``truth`` must be expressible in the model.
    true_poses : sequence of ndarray, shape (M_k, 3), optional

    Returns
    -------
    covariance : ndarray, shape (P, P)
        Lower bound on the covariance of an unbiased estimator (skews in rad, lengths in m).
    names : tuple of str
    """
    options = options or EstimationOptions()
    runs, layout = prepare_runs(logs, truth, options)
    if true_poses is not None:
        runs = [replace(r, gt_pose=np.asarray(tp, float)) for r, tp in
                zip(runs, true_poses, strict=True)]
    p = np.zeros(layout.size)
    p[: layout.n_model] = truth.params(layout.model)
    cov = marginal_covariance(runs, layout, p, truth.beta, options)
    return cov, layout.names
