"""One robot of a batch: drawn, simulated, calibrated with every model, bounded, dead-reckoned
and filtered on a held-out run (:func:`run_robot`)."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from calib import kinematics
from calib.errors import OmnicalError
from calib.estimate import EstimationOptions, calibrate, cramer_rao_bound
from calib.evaluate import track_errors
from calib.odometry.batch import run_batch
from calib.odometry.ekf import OdometryConfig
from calib.robot import Calibration, Robot
from calib.runlog import RunLog
from calib.studies import evaluate_robots, filter_track_at_truth
from calib.types import (
    ModelName,
)
from sim.kinematic import SlipSettings
from sim.sensors import EncoderSettings, MocapSettings, SensorSettings, simulate_run
from sim.trajectories import make_trajectory
from sim.truth import draw_truth
from sim.validation.scenario import ODOMETRY_ROBOTS, Scenario


# ---------------------------------------------------------------------------- one robot
def robot_seed(seed: int, index: int) -> np.random.SeedSequence:
    """Robot ``index``'s seed: child ``index`` of ``SeedSequence(seed)``.

    The same as ``SeedSequence(seed).spawn(n)[index]`` for any ``n > index``, so a robot's
    draws depend on neither the batch size nor the order or place it is computed in.
    """
    return np.random.SeedSequence(seed, spawn_key=(index,))


def draw_robot(scenario: Scenario, nominal: Robot, rng: np.random.Generator) -> Calibration:
    """A true robot of the scenario (:func:`sim.truth.draw_truth`; a shared truth keeps wheel
    1's radius and arm for all wheels) with its marker offset."""
    cal = draw_truth(nominal, rng, scenario.skew_max_deg, scenario.radius_frac,
                     scenario.arm_frac, scenario.marker_offset_mm * 1e-3, scenario.marker_yaw_deg)
    if scenario.truth_model == "shared":
        p = cal.robot.params("per-wheel")
        n = nominal.n_wheels
        robot = cal.robot.with_params("shared", np.r_[p[:n], p[n], p[2 * n]])
        cal = replace(cal, robot=robot)
    return cal


def scenario_sensors(scenario: Scenario) -> tuple[SensorSettings, SlipSettings]:
    sensors = SensorSettings(
        encoder=EncoderSettings(rate_hz=scenario.encoder_rate_hz,
                                jitter_s=scenario.encoder_jitter_ms * 1e-3),
        mocap=MocapSettings(rate_hz=scenario.mocap_rate_hz,
                            sigma_pos_m=scenario.mocap_noise_mm * 1e-3,
                            sigma_yaw_deg=scenario.mocap_noise_deg))
    slip = SlipSettings(slip_sigma=scenario.slip_sigma,
                        burst_rate_hz=scenario.slip_burst_rate_hz,
                        burst_slip_sigma=scenario.burst_slip_sigma,
                        wheel_walk=scenario.wheel_walk)
    return sensors, slip


def one_line(exc: BaseException, limit: int = 200) -> str:
    """An exception as one short line (gtsam's messages span many)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def model_key(model: str) -> str:
    return model.replace("-", "_")


def parameter_names(scenario: Scenario, model: ModelName, n_wheels: int = 3) -> tuple[str, ...]:
    """Names of the parameters compared with the truth for ``model`` (model, then marker)."""
    names = kinematics.ParamModel.named(model, n_wheels).names
    return tuple(names) + (("marker_x", "marker_y") if scenario.estimate_marker else ())


def run_robot(scenario: Scenario, seed: int, index: int,
              nominal: Robot | None = None) -> dict[str, Any]:
    """Simulate, calibrate, bound and evaluate one robot of a scenario: one result row.

    The robot's four random streams (truth, trajectory, calibration run, held-out run) are the
    children of :func:`robot_seed`; the row is the same wherever and whenever it is computed,
    except its ``seconds_*`` timings.

    Parameters
    ----------
    scenario : Scenario
        Without a sweep (one of :attr:`Scenario.points`).
    seed : int
        The batch seed.
    index : int
        The robot's number in the batch.
    nominal : Robot, optional
        Default OMR IV.

    Returns
    -------
    dict
        Flat row: ``robot``, ``seed``; the truth ``true_<param>``; per model ``<m>`` (``shared``,
        ``per_wheel``): ``<m>_status`` (``ok``, ``unreliable`` or ``failed``), ``<m>_reason``,
        and per parameter ``<m>_err_<p>`` (estimate - truth), ``<m>_std_<p>`` (reported std)
        and ``<m>_crb_<p>`` (Cramer-Rao std) in rad and m; held-out odometry
        ``dr_final_<robot>_m``, ``dr_ape_<robot>_m`` (dead reckoning) and ``ekf_final_<robot>_m``
        (EKF) for the robots of :data:`ODOMETRY_ROBOTS` (NaN for a model that failed); and
        ``seconds_<step>`` for simulate, crb/calibrate per model, evaluate, ekf and total.
    """
    t_start = time.perf_counter()
    nominal = nominal or Robot.nominal_omr4()
    truth_rng, traj_rng, sim_rng, held_rng = (np.random.default_rng(s) for s in
                                              robot_seed(seed, index).spawn(4))
    row: dict[str, Any] = {"robot": index, "seed": seed}
    seconds: dict[str, float] = {}
    truth = draw_robot(scenario, nominal, truth_rng)
    true_pw = truth.robot.params("per-wheel")
    for name, v in zip(kinematics.ParamModel.per_wheel(nominal.n_wheels).names, true_pw,
                       strict=True):
        row[f"true_{name}"] = float(v)
    row["true_marker_x"] = truth.mocap_extrinsic.x_m
    row["true_marker_y"] = truth.mocap_extrinsic.y_m

    t = time.perf_counter()
    sensors, slip = scenario_sensors(scenario)
    cal_run = simulate_run(nominal, truth, make_trajectory(scenario.trajectory,
                                                           scenario.duration_s, traj_rng),
                           scenario.duration_s, sim_rng, sensors, slip, name=f"robot{index}")
    held = simulate_run(nominal, truth, make_trajectory(scenario.held_out_trajectory,
                                                        scenario.held_out_s, held_rng),
                        scenario.held_out_s, held_rng, sensors, slip,
                        name=f"robot{index}-held-out")
    seconds["simulate"] = time.perf_counter() - t

    calibrated: dict[str, Calibration | None] = {}
    for model in scenario.models:
        key = model_key(model)
        names = parameter_names(scenario, model, nominal.n_wheels)
        true_vec = np.r_[truth.robot.params(model),
                         [truth.mocap_extrinsic.x_m, truth.mocap_extrinsic.y_m]
                         if scenario.estimate_marker else []]
        # the scenario's own noise levels, given (as a noise flag gives them), unless the
        # scenario asks for them to be estimated from the residuals as calibrate does
        opts = EstimationOptions(model=model, marker_offset=scenario.estimate_marker,
                                 noise=scenario.noise_model(),
                                 estimate_noise=scenario.estimate_noise)
        status, reason = "ok", ""
        err = std = crb = np.full(len(names), np.nan)
        calibrated[key] = None
        t = time.perf_counter()
        try:
            result = calibrate([cal_run.log], nominal, opts, scenario.estimator)
            sol = result.solution
            err = sol.p[: len(names)] - true_vec
            std = np.sqrt(np.diag(sol.covariance))[: len(names)]
            calibrated[key] = result.calibration
            noise = result.calibration.noise
            if scenario.estimate_noise and noise is not None and noise.estimated:
                row[f"{key}_noise_jitter_ms"] = float(noise.stamp_jitter_ms or 0.0)
                row[f"{key}_noise_slip"] = float(noise.slip or 0.0)
                row[f"{key}_noise_wheel_walk"] = float(noise.wheel_walk or 0.0)
                row[f"{key}_noise_mocap_mm"] = float(noise.mocap_sigma_mm or 0.0)
                row[f"{key}_noise_mocap_deg"] = float(noise.mocap_sigma_deg or 0.0)
            if not result.reliable:
                status, reason = "unreliable", "; ".join(result.messages)
        except OmnicalError as exc:
            status, reason = "failed", f"{type(exc).__name__}: {one_line(exc)}"
        seconds[f"calibrate_{key}"] = time.perf_counter() - t
        t = time.perf_counter()
        try:
            bound, _ = cramer_rao_bound([cal_run.log], truth.robot, opts, [cal_run.truth_pose])
            crb = np.sqrt(np.diag(bound))[: len(names)]
        except (OmnicalError, RuntimeError, np.linalg.LinAlgError) as exc:
            # gtsam reports an indeterminate system as a bare RuntimeError
            if status == "ok":
                status = "failed"
            reason = "; ".join(x for x in (reason, f"bound: {one_line(exc)}") if x)
        seconds[f"crb_{key}"] = time.perf_counter() - t
        row[f"{key}_status"], row[f"{key}_reason"] = status, reason
        for i, name in enumerate(names):
            row[f"{key}_err_{name}"] = float(err[i])
            row[f"{key}_std_{name}"] = float(std[i])
            row[f"{key}_crb_{name}"] = float(crb[i])

    # held-out odometry, against the noise-free true base pose
    truth_log = replace(held.log, gt_pose=held.truth_pose)
    robots = {"nominal": nominal}
    for key in ("shared", "per_wheel"):
        cal = calibrated.get(key)
        if cal is not None:
            robots[key] = cal.robot
    robots["true"] = truth.robot
    t = time.perf_counter()
    dr = evaluate_robots([truth_log], robots)
    seconds["evaluate"] = time.perf_counter() - t
    t = time.perf_counter()
    ekf = ekf_final_errors(truth_log, robots)
    seconds["ekf"] = time.perf_counter() - t
    for key in ODOMETRY_ROBOTS:
        errs = dr.get(key)
        row[f"dr_final_{key}_m"] = errs[0].final_position_m if errs else math.nan
        row[f"dr_ape_{key}_m"] = errs[0].ape_rmse_m if errs else math.nan
        row[f"ekf_final_{key}_m"] = ekf.get(key, math.nan)
    seconds["total"] = time.perf_counter() - t_start
    for step, s in seconds.items():
        row[f"seconds_{step}"] = float(s)
    return row


def ekf_final_errors(log: RunLog, robots: Mapping[str, Robot]) -> dict[str, float]:
    """Final position error (m) of the odometry EKF (encoders only) per robot on one run.

    All robots are filtered together by the batched path (:func:`calib.odometry.batch.run_batch`,
    each robot taken as exact), each started at the ground-truth pose of the first encoder
    stamp; the error is taken at the last ground-truth stamp the track spans.

    Parameters
    ----------
    log : RunLog
        With ground truth.
    robots : mapping of str to Robot

    Returns
    -------
    dict of str to float
    """
    labels = list(robots)
    configs = [OdometryConfig.for_robot(robots[k]) for k in labels]
    heading = np.unwrap(log.gt_pose[:, 2])
    t0 = log.enc_t[0]
    start = np.array([np.interp(t0, log.gt_t, log.gt_pose[:, 0]),
                      np.interp(t0, log.gt_t, log.gt_pose[:, 1]),
                      np.interp(t0, log.gt_t, heading)])
    runs = run_batch([log] * len(labels), configs, np.tile(start, (len(labels), 1)))
    out = {}
    for label, run in zip(labels, runs, strict=True):
        t, est, truth = filter_track_at_truth(log, run)
        out[label] = track_errors(log.name, t, est, truth).final_position_m
    return out
