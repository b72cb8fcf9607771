"""``calibrate``: runs and a nominal robot in, a calibration with honest uncertainty out.

Pipeline: prepare the runs (:mod:`calib.estimate.problem`), the linear initialiser
(:mod:`calib.estimate.initial`), one back end of :data:`calib.estimate.backends.BACKENDS` from
that start; with ``model="auto"`` (or ``compare_models``) the per-wheel fit first, a Wald test of
equal wheels, and the shared fit from the per-wheel solution when the test allows it
(:mod:`calib.estimate.model_select`). Then the misfit check (a set-aside share or variance factor
beyond the noise model's inflates the std and is named), the identifiability analysis, and the
plausibility of the result against the nominal robot (a unit mistake is named, exit code 1).
:func:`cramer_rao_bound` evaluates the graph's information at the true values of a scenario.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from calib import kinematics, se2
from calib.errors import EstimateUnreliable, EstimationError, InputError
from calib.estimate.backends import BACKENDS, ESTIMATORS
from calib.estimate.consistency import MIN_CLUSTER_RUNS
from calib.estimate.graph import gtsam_reason, marginal_covariance
from calib.estimate.identifiability import Identifiability, analyse, motion_summary
from calib.estimate.initial import geometry_from_forward, linear_forward_matrix
from calib.estimate.model_select import (
    Misfit,
    ModelTest,
    block_inflation,
    misfit_check,
    shared_start,
    wald_test,
)
from calib.estimate.noise import describe_noise
from calib.estimate.options import EstimationOptions
from calib.estimate.problem import MIN_SAMPLES, Layout, RunData, prepare_runs
from calib.estimate.solution import Solution
from calib.estimate.variance import estimate_noise
from calib.robot import Calibration, MocapExtrinsic, NoiseRecord, Robot
from calib.runlog import RunLog
from calib.types import MODEL_NAMES, Array, EstimatorChoice, EstimatorName

__all__ = ["CORRELATED_INFLATION", "ESTIMATORS", "PLAUSIBLE_FACTOR", "CalibrationResult",
           "calibrate", "check_plausible", "cramer_rao_bound", "dense_ground_truth",
           "initial_guess"]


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
    for k, run in enumerate(runs):
        kb = layout.gyro_bias_index(k)
        if kb is not None and run.gyro is not None:
            p[kb] = gyro_bias_start(run)
    return p


def gyro_bias_start(run: RunData) -> float:
    """A run's gyro bias from its fixes: (gyro heading change - fixes') / time, rad/s.

    Over the fixes' span the gyro covers; the fixes' heading change (known modulo a turn) is
    taken within half a turn of the gyro's. 0 when the gyro covers no span between fixes.
    """
    assert run.gyro is not None
    ta, tb = run.gt_t[:-1], run.gt_t[1:]
    ok = run.gyro.covers(ta, tb)
    if not ok.any():
        return 0.0
    g = run.gyro.integral(ta[ok], tb[ok])
    fix = np.diff(run.gt_pose[:, 2])[ok]
    miss = -se2.wrap_angle(fix - g)  # gyro minus fixes, per span
    return float(np.sum(miss) / np.sum(tb[ok] - ta[ok]))


def _to_calibration(robot: Robot, layout: Layout, sol: Solution, estimator: EstimatorName,
                    runs: Sequence[RunData], ident: Identifiability,
                    selection: dict[str, Any] | None = None,
                    misfit: Misfit | None = None) -> Calibration:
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
    if layout.has_gyro:
        fit["gyro"] = gyro_record(layout, p, sol.covariance, runs)
    if selection is not None:
        fit["model_selection"] = selection
        fit["notes"].append(f"model {model.name}: {selection['why']}")
    if model.name == "per-wheel" and not layout.marker:
        fit["notes"].append(PER_WHEEL_NOTE)
    if misfit is not None:
        fit["misfit"] = misfit.record(layout.names)
        if misfit.flagged:
            fit["notes"].append(misfit.sentence())
    return Calibration(fitted, model.name, std, layout.names, cov, ext, fit)


def gyro_record(layout: Layout, p: Array, cov: Array, runs: Sequence[RunData]) -> dict[str, Any]:
    """The ``fit.gyro`` section: the gyro's scale error, delay and each run's bias, with std.

    ``scale_error`` is ``c`` of true rate = (1 - c) (measured rate - bias) (dimensionless),
    ``delay_s`` how late the gyro's stamps are on the encoders' (s), ``bias_radps`` the bias of
    each run whose gyro was used (rad/s).
    """
    ks, kd = layout.gyro_scale_index, layout.gyro_delay_index
    assert ks is not None and kd is not None
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    bias, bias_std = {}, {}
    for k, r in enumerate(runs):
        kb = layout.gyro_bias_index(k)
        if kb is not None:
            bias[r.name], bias_std[r.name] = float(p[kb]), float(std[kb])
    return {"scale_error": float(p[ks]), "scale_error_std": float(std[ks]),
            "delay_s": float(p[kd]), "delay_std_s": float(std[kd]), "bias_radps": bias,
            "bias_std_radps": bias_std, "knot_step_s": _knot_step(runs)}


def _knot_step(runs: Sequence[RunData]) -> float | None:
    """Median spacing of the pose variables of the gyro runs, s (None without knots)."""
    gaps = [np.diff(r.pose_t) for r in runs if r.knot_t.size]
    return float(np.median(np.concatenate(gaps))) if gaps else None


#: The note of a per-wheel calibration without a marker offset.
PER_WHEEL_NOTE = ("per-wheel model without a marker offset: a marker shift is the arms' first "
                  "harmonic over the wheels, so the arms are those of the ground truth's origin "
                  "(the mocap body), and the two cannot be estimated together")

#: A fitted radius or arm beyond this factor of the nominal robot's is not calibrated
#: (:func:`check_plausible`).
PLAUSIBLE_FACTOR = 1.5

#: Ratios of fitted to nominal lengths that name a unit mistake: (ratio, radius and arm both
#: scaled, what it says). Within a factor 1.3 of the ratio.
_UNIT_MISTAKES: tuple[tuple[float, bool, str], ...] = (
    (1000.0, True, "the ground-truth positions look like millimetres read as metres"),
    (100.0, True, "the ground-truth positions look like centimetres read as metres"),
    (1e-3, True, "the ground-truth positions look like metres where millimetres were meant"),
    (1.0 / np.degrees(1.0), False, "the wheel angles look like degrees read as radians"),
    (np.degrees(1.0), False, "the wheel angles look like radians read as degrees"),
    (1.0 / (2 * np.pi), False, "the wheel angles look like revolutions read as radians"),
)


def check_plausible(nominal: Robot, fitted: Robot) -> None:
    """Refuse a fit whose radii or arms are far from the nominal robot's.

    Raises
    ------
    EstimateUnreliable
        When a fitted radius or arm differs from the nominal one by more than
        :data:`PLAUSIBLE_FACTOR`, with one line naming the likely unit mistake (millimetres as
        metres, degrees as radians, a ``ticks_per_rev`` that does not match the log).
    """
    rr = np.array([f.radius_m / n.radius_m for f, n in zip(fitted.wheels, nominal.wheels,
                                                            strict=True)])
    ra = np.array([f.arm_m / n.arm_m for f, n in zip(fitted.wheels, nominal.wheels,
                                                     strict=True)])
    if not (np.all(np.isfinite(rr)) and np.all(np.isfinite(ra))):
        raise EstimateUnreliable("the fit gave a radius or arm that is not a finite number")
    lo, hi = 1.0 / PLAUSIBLE_FACTOR, PLAUSIBLE_FACTOR
    if np.all((rr > lo) & (rr < hi) & (ra > lo) & (ra < hi)):
        return
    r_med, a_med = float(np.median(rr)), float(np.median(ra))
    arms_ok = lo < a_med < hi
    likely = None
    for ratio, both, what in _UNIT_MISTAKES:
        if abs(np.log(r_med / ratio)) < np.log(1.3) and (
                abs(np.log(a_med / ratio)) < np.log(1.3) if both else arms_ok):
            likely = what
            break
    if likely is None and arms_ok:
        likely = (f"the robot's ticks_per_rev ({nominal.ticks_per_rev:g}) may not match the "
                  f"log's (about {nominal.ticks_per_rev * r_med:.4g} would fit)")
    if likely is None:
        likely = "check the units of the log and the robot file"
    raise EstimateUnreliable(
        f"the fitted radius {r_med * nominal.wheels[0].radius_m * 1e3:.4g} mm and arm "
        f"{a_med * nominal.wheels[0].arm_m * 1e3:.4g} mm are {r_med:.3g}x and {a_med:.3g}x the "
        f"nominal robot's (at most {PLAUSIBLE_FACTOR:g}x is plausible): {likely}")


def dense_ground_truth(logs: Sequence[RunLog]) -> bool:
    """Whether every run's ground truth is dense mocap (not a few pose fixes measured by hand).

    Dense: at least :data:`calib.estimate.problem.MIN_SAMPLES` poses at intervals under 1 s,
    and not declared as pose fixes (``meta["ground_truth"] == "fixes"``).
    """
    for r in logs:
        if not r.has_ground_truth or r.meta.get("ground_truth") == "fixes":
            return False
        t = np.asarray(r.gt_t, dtype=float)
        if t.size < MIN_SAMPLES or float(np.median(np.diff(t))) >= 1.0:
            return False
    return True


def _noise_record(runs: Sequence[RunData], layout: Layout, sol: Solution, robot: Robot,
                  options: EstimationOptions, log: Callable[[str], None]) -> NoiseRecord:
    """The file's ``noise`` section: estimated by variance components, else the options'."""
    given = options.noise
    if options.estimate_noise:
        # From the levels the back end ended at (the graph's own variance components) when
        # they are all positive: a few iterations at the final calibration.
        used = sol.extra.get("noise", given)
        start = used if min(used.slip_sigma, used.sigma_pos_m, used.sigma_yaw_deg) > 0 else given
        try:
            est = estimate_noise(runs, layout, sol.p, robot.beta, start, max_iterations=30)
        except EstimationError as exc:
            log(f"noise: not estimated ({exc}); the section keeps the assumed levels")
        else:
            n = est.noise
            log(f"noise: {describe_noise(n)} (variance components, {est.iterations} "
                "iterations)")
            return NoiseRecord(n.slip_sigma, n.sigma_pos_m * 1e3, n.sigma_yaw_deg, True,
                               n.wheel_walk, n.stamp_jitter_s * 1e3)
    return NoiseRecord(given.slip_sigma, given.sigma_pos_m * 1e3, given.sigma_yaw_deg, False,
                       given.wheel_walk, given.stamp_jitter_s * 1e3)


def calibrate(
    logs: Sequence[RunLog], robot: Robot, options: EstimationOptions | None = None,
    estimator: EstimatorChoice = "graph", log: Callable[[str], None] = lambda m: None,
) -> CalibrationResult:
    """Estimate the robot's skews, radii and arms from logged runs with ground truth.

    Parameters
    ----------
    logs : sequence of RunLog
        Runs with encoder ticks and ground-truth poses, wheels in the robot's order.
    robot : Robot
        Nominal robot (drive directions, encoder signs, ticks per revolution).
    options : EstimationOptions, optional
        With ``model="auto"`` the model is chosen from the data (the per-wheel fit, a Wald
        test of equal wheels, the shared fit from there when the test allows it); the choice,
        the statistic and why are in ``calibration.fit["model_selection"]``, the misfit check
        in ``calibration.fit["misfit"]``.
    estimator : {"graph", "lsq", "windowed", "auto"}
        The back end (:data:`calib.estimate.backends.BACKENDS`). ``windowed`` fixes the poses
        to the mocap and fits relative poses over windows of ``options.window_s``: less
        efficient on clean data, more robust to unmodelled, time-correlated errors of real
        robots. ``auto`` (the CLI's default): ``graph``, refitted with ``windowed`` when the
        graph fit's scores scatter over runs or time blocks beyond
        :data:`CORRELATED_INFLATION` times what its noise model says (the record is in
        ``calibration.fit["estimator_selection"]``).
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
        For runs too short or too poorly excited to determine the model, and for a linear
        start or a fit whose radii or arms are far from the nominal robot's
        (:func:`check_plausible`: a unit mistake, named).
    """
    options = options or EstimationOptions()
    if estimator != "auto" and estimator not in BACKENDS:
        raise InputError(f"unknown estimator {estimator!r}: expected one of "
                         f"{('auto', *ESTIMATORS)}")
    est: EstimatorName = "graph" if estimator == "auto" else estimator
    for r in logs:
        if r.n_wheels != robot.n_wheels:
            raise EstimationError(
                f"{r.source}: run {r.name!r} has {r.n_wheels} wheels, the robot {robot.n_wheels}"
            )
    select = options.model == "auto" or (options.model == "shared" and options.compare_models)
    # With a choice to make, the per-wheel fit (never with a marker offset) comes first.
    first = replace(options, model="per-wheel" if select else options.model,
                    marker_offset=options.marker_offset and not select)
    runs, layout = prepare_runs(logs, robot, first)
    log(f"calibrate: {len(runs)} runs, {sum(r.gt_t.size for r in runs)} ground-truth samples, "
        f"model {options.model}, estimator {estimator}")
    _check_excitation(runs)
    p0 = initial_guess(runs, layout, robot, options.window_s)
    initial = robot.with_params(layout.model, p0[: layout.n_model])
    check_plausible(robot, initial)  # a unit mistake shows in the linear fit already
    try:
        sol = BACKENDS[est](runs, layout, p0, robot.beta, first, log)
    except EstimateUnreliable as exc:
        if estimator != "auto" or layout.has_gyro:  # windowed has no poses for the gyro
            raise
        # The graph found its system singular: the windowed back end's identifiability
        # analysis says whether the data really leave a gauge.
        why = f"the graph back end failed: {str(exc).splitlines()[0].split(' (')[0]}"
        log(f"estimator: windowed ({why})")
        est = "windowed"
        sol = BACKENDS[est](runs, layout, p0, robot.beta, first, log)
        used = replace(first, noise=sol.extra.get("noise", first.noise))
        est_record: dict[str, Any] | None = {"requested": "auto", "chosen": est, "why": why}
    else:
        used = replace(first, noise=sol.extra.get("noise", first.noise))
        est_record = None
    honest: tuple[Solution, Array, float] | None = None  # the graph fit's, for the model test
    if estimator == "auto" and est_record is None:
        honest_cov, inflation = _honest_covariance(sol, runs, layout, robot, used, est)
        honest = (sol, honest_cov, inflation)
        clusters = "runs" if len(runs) >= MIN_CLUSTER_RUNS else "time blocks"
        est_record = {"requested": "auto", "graph_std_inflation": inflation,
                      "threshold": CORRELATED_INFLATION, "clusters": clusters}
        if inflation > CORRELATED_INFLATION and layout.has_gyro:
            why = (f"the graph fit's scores scatter over {clusters} {inflation:.2g}x beyond its "
                   f"white-noise model (more than {CORRELATED_INFLATION:g}x), but the windowed "
                   "back end cannot use the gyro; the std carries the inflation")
            log(f"estimator: graph ({why})")
        elif inflation > CORRELATED_INFLATION:
            why = (f"the errors are correlated in time: the graph fit's scores scatter over "
                   f"{clusters} {inflation:.2g}x beyond its white-noise model (more than "
                   f"{CORRELATED_INFLATION:g}x), and the windowed back end is robust to that")
            log(f"estimator: windowed ({why})")
            est = "windowed"
            # The configured levels scaled to the windows' residuals, not the graph's
            # components (calib.estimate.noise.scaled_noise says why).
            from calib.estimate.windowed import scaled_window_noise  # scipy.optimize: lazily

            wnoise = scaled_window_noise(runs, layout, sol.p, robot.beta, first)
            log(f"windowed: windows weighed at {describe_noise(wnoise)}")
            sol = BACKENDS[est](runs, layout, sol.p, robot.beta, replace(first, noise=wnoise),
                                log)
            used = replace(used, noise=sol.extra.get("noise", used.noise))
        else:
            why = (f"the graph fit's scores scatter over {clusters} at most {inflation:.2g}x "
                   f"its noise model's (at most {CORRELATED_INFLATION:g}x)")
            log(f"estimator: graph ({why})")
        est_record.update(chosen=est, why=why)
    selection = None
    if select:
        # the model test reuses the estimator choice's covariance when the fit is the same
        sol, layout, used, selection = _choose_model(
            runs, layout, sol, robot, options, used, est, log,
            honest[1:] if honest is not None and honest[0] is sol else None)
    ref_vf = 1.0
    if selection is not None and selection["chosen"] == "shared":
        ref_vf = min(1.0, float(selection["per_wheel_variance_factor"]))
    sol, misfit = _check_misfit(sol, runs, layout, robot, used, est, log, ref_vf)
    ident = analyse(sol.information, layout, sol.p, runs)
    cal = _to_calibration(robot, layout, sol, est, runs, ident, selection, misfit)
    if est_record is not None:
        cal = replace(cal, fit={**cal.fit, "estimator_selection": est_record})
    check_plausible(robot, cal.robot)
    # The noise section: the variance components at the final calibration, or the configured
    # levels as given without estimate_noise.
    cal = replace(cal, noise=_noise_record(runs, layout, sol, robot, options, log))
    return CalibrationResult(cal, sol, initial, ident, layout, runs)


#: The ``auto`` estimator turns to ``windowed`` when the graph fit's std inflation from the
#: scatter over runs or time blocks exceeds this (simulated white-noise logs: about 1.4;
#: the OptiOdom sessions: 3 to 9).
CORRELATED_INFLATION = 2.5


def _honest_covariance(sol: Solution, runs: Sequence[RunData], layout: Layout, robot: Robot,
                       options: EstimationOptions, estimator: EstimatorName,
                       ) -> tuple[Array, float]:
    """The solution's covariance, inflated by time blocks when there are too few runs.

    Returns the covariance and the largest std inflation over the noise model's (the back
    end's run-to-run inflation with :data:`MIN_CLUSTER_RUNS` runs or more, else the time
    blocks' of the factor graph's scores, for ``graph`` and ``lsq`` whose objective that is).
    """
    if len(runs) >= MIN_CLUSTER_RUNS or estimator == "windowed":
        # The back end's run-to-run inflation is in it.
        return sol.covariance, float(np.max(sol.extra.get("std_inflation", [1.0])))
    infl = block_inflation(sol, runs, layout, robot.beta, options)
    return sol.covariance * np.outer(infl, infl), float(np.max(infl))


def _choose_model(
    runs: Sequence[RunData], layout_pw: Layout, sol_pw: Solution, robot: Robot,
    options: EstimationOptions, used: EstimationOptions, estimator: EstimatorName,
    log: Callable[[str], None], honest: tuple[Array, float] | None = None,
) -> tuple[Solution, Layout, EstimationOptions, dict[str, Any]]:
    """Test the per-wheel fit for equal wheels and fit shared from it when allowed.

    Returns the chosen solution, its layout, the options it was fitted with and the
    ``fit.model_selection`` record. The shared fit keeps the per-wheel fit's noise levels (a
    wrong model must not pass as noise). ``honest``: :func:`_honest_covariance` of
    ``sol_pw`` when the caller has it already (the estimator choice of ``auto``).
    """
    cov, inflation = (honest if honest is not None else
                      _honest_covariance(sol_pw, runs, layout_pw, robot, used, estimator))
    test: ModelTest = wald_test(sol_pw, layout_pw, robot.beta, options.marker_offset, cov)
    verdict = (f"Wald statistic {test.statistic:.3g} of the per-wheel fit's {test.tested} "
               f"{'>' if test.rejects_shared else '<='} {test.threshold:.3g} (chi^2, {test.dof} "
               f"dof, level {test.record()['level']:g})")
    record: dict[str, Any] = {"requested": options.model, **test.record(),
                              "per_wheel_std_inflation": inflation,
                              "per_wheel_variance_factor": sol_pw.variance_factor}
    if options.model == "auto" and test.rejects_shared:
        why = f"the wheels differ: {verdict}"
        log(f"model: per-wheel ({why})")
        record.update(chosen="per-wheel", why=why)
        return sol_pw, layout_pw, used, record
    layout_sh = Layout(kinematics.ParamModel.shared(robot.n_wheels), options.marker_offset,
                       layout_pw.clock_runs, layout_pw.gyro)
    start = shared_start(sol_pw, layout_pw, layout_sh, robot.beta)
    opts_sh = replace(used, model="shared", marker_offset=options.marker_offset,
                      estimate_noise=False)
    sol_sh = BACKENDS[estimator](runs, layout_sh, start, robot.beta, opts_sh, log)
    if options.model == "auto":
        why = f"the data do not tell the wheels apart: {verdict}"
    elif test.rejects_shared:
        why = f"forced by --model shared, although the wheels differ: {verdict}"
        log(f"warning: the shared model was asked for, but the wheels differ ({verdict}): "
            "the per-wheel model fits these data better")
    else:
        why = f"forced; the test agrees: {verdict}"
    log(f"model: shared ({why})")
    record.update(chosen="shared", why=why)
    return sol_sh, layout_sh, opts_sh, record


def _check_misfit(sol: Solution, runs: Sequence[RunData], layout: Layout, robot: Robot,
                  options: EstimationOptions, estimator: EstimatorName,
                  log: Callable[[str], None], reference_vf: float = 1.0,
                  ) -> tuple[Solution, Misfit]:
    """The misfit check, and the std inflated to match when it flags the fit.

    Not with pose fixes: a few poses a run leave neither a share nor a scatter to judge.
    """
    dof = 3 * sum(r.gt_t.size - 1 for r in runs) - layout.size
    mis = misfit_check(sol, runs, estimator, options.robust_k, dof, reference_vf)
    if any(r.fixes for r in runs):
        return sol, replace(mis, flagged=False, reasons=("not checked on pose fixes",))
    if not mis.flagged:
        return sol, mis
    base = np.asarray(sol.extra.get("std_inflation", np.ones(layout.size)), dtype=float)
    if len(runs) >= MIN_CLUSTER_RUNS:
        infl, clusters = np.ones(layout.size), f"{len(runs)} runs"
    elif estimator == "windowed":  # the time blocks' scores are the factor graph's
        infl, clusters = np.ones(layout.size), ""
    else:
        infl = block_inflation(sol, runs, layout, robot.beta, options)
        clusters = "time blocks of the runs"
    sol = replace(sol, covariance=sol.covariance * np.outer(infl, infl),
                  extra={**sol.extra, "std_inflation": base * infl})
    mis = replace(mis, inflation=base * infl, clusters=clusters)
    log(f"warning: {mis.sentence()}")
    return sol, mis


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
        True base poses at each run's ground-truth stamps (with a gyro, the knots between
        pose fixes start from the truth robot's dead reckoning off them).

    Returns
    -------
    covariance : ndarray, shape (P, P)
        Lower bound on the covariance of an unbiased estimator (skews in rad, lengths in m).
    names : tuple of str

    Raises
    ------
    EstimateUnreliable
        When the factor graph is singular at the truth (a gauge the runs cannot fix).
    """
    options = options or EstimationOptions()
    if options.model not in MODEL_NAMES:
        raise InputError(f"the Cramer-Rao bound needs a model ({MODEL_NAMES}), got "
                         f"{options.model!r}")
    runs, layout = prepare_runs(logs, truth, options)
    if true_poses is not None:
        runs = [replace(r, gt_pose=np.asarray(tp, float)) for r, tp in
                zip(runs, true_poses, strict=True)]
        # Knots between fixes start from the dead reckoning off the (now true) fixes.
        runs = [r if r.gyro is None else r.with_gyro(r.gyro, options.gyro_step_s)
                for r in runs]
    p = np.zeros(layout.size)
    p[: layout.n_model] = truth.params(layout.model)
    try:
        cov = marginal_covariance(runs, layout, p, truth.beta, options)
    except RuntimeError as exc:  # GTSAM's indeterminant system
        raise EstimateUnreliable(
            "the Cramer-Rao bound does not exist for these runs: the factor graph is singular "
            f"at the truth ({gtsam_reason(exc)})") from None
    return cov, layout.names
