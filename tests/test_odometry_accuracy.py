"""What the odometry is for, on simulated logs (issue 8, "Done when"):

- the EKF with the calibrated robot ends within 1.1x of the final position error of the EKF with
  the true robot, and at most 0.2x that of the nominal robot (skewed robots, several seeds);
- consistency over 50 Monte Carlo runs of 90 s: the mean pose NEES at 30, 60 and 90 s lies in
  the 95 % chi-square interval (a) with the true robots and (b) with true robots drawn from a
  calibration's covariance and the consider treatment on; without it (b) is overconfident;
- with 5 % bursty slip and a gyro, gating cuts the heading error at least in half.

The Monte Carlo runs go through the batched path, which tests/test_odometry_batch.py ties to
the filterpy path.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from calib import se2
from calib.estimate import EstimationOptions, calibrate
from calib.odometry.batch import run_batch
from calib.odometry.ekf import GyroNoise, OdometryConfig
from calib.robot import Robot
from sim import GyroSettings, SensorSettings, SlipSettings, draw_truth, exciting, simulate_run

NOMINAL = Robot.nominal_omr4()
SLIP = SlipSettings(slip_sigma=0.01)
pytestmark = pytest.mark.slow


def _final_position_error(run, truth_pose) -> float:
    return float(np.hypot(*(run.track.pose[-1, :2] - truth_pose[-1, :2])))


def test_calibrated_robot_is_as_good_as_the_true_one_and_far_better_than_nominal():
    tests, cfgs = [], {"true": [], "calibrated": [], "nominal": []}
    for seed in range(5):
        rng = np.random.default_rng(100 + seed)
        truth = draw_truth(NOMINAL, rng)  # skews +-3 deg, radii and arms +-2 % per wheel
        cal_log = simulate_run(NOMINAL, truth, exciting(rng, 45.0), 45.0, rng,
                               SensorSettings(), SLIP).log
        result = calibrate([cal_log], NOMINAL, EstimationOptions(model="per-wheel"))
        assert result.reliable
        tests.append(simulate_run(NOMINAL, truth, exciting(rng, 45.0), 45.0, rng,
                                  SensorSettings(), SLIP))
        cfgs["true"].append(OdometryConfig.for_robot(truth.robot))
        cfgs["calibrated"].append(OdometryConfig.from_calibration(result.calibration))
        cfgs["nominal"].append(OdometryConfig.for_robot(NOMINAL))
    logs = [t.log for t in tests]
    exact = run_batch(logs * 2, cfgs["true"] + cfgs["nominal"])  # one batch: same settings
    runs = {"true": exact[:5], "nominal": exact[5:],
            "calibrated": run_batch(logs, cfgs["calibrated"])}
    mean = {k: float(np.mean([_final_position_error(r, t.truth_enc_pose)
                              for r, t in zip(v, tests, strict=True)])) for k, v in runs.items()}
    # measured: true 1.41 mm, calibrated 1.40 mm (ratio 0.99), nominal 80 mm (ratio 0.017)
    assert mean["calibrated"] <= 1.1 * mean["true"], mean
    assert mean["calibrated"] <= 0.2 * mean["nominal"], mean


def _mean_nees(runs, truths, stamps_s=(30.0, 60.0, 90.0)) -> list[float]:
    out = []
    for ts in stamps_s:
        vals = []
        for run, tp in zip(runs, truths, strict=True):
            k = int(np.searchsorted(run.track.t, ts))
            e = run.track.pose[k] - tp[k]
            e[2] = se2.wrap_angle(e[2])
            vals.append(float(e @ np.linalg.solve(run.track.pose_cov[k], e)))
        out.append(float(np.mean(vals)))
    return out


@pytest.fixture(scope="module")
def monte_carlo():
    """50 runs of 90 s, each of a true robot drawn from a calibration's covariance."""
    rng = np.random.default_rng(2024)
    truth0 = draw_truth(NOMINAL, rng).robot
    cal_log = simulate_run(NOMINAL, truth0, exciting(rng, 20.0), 20.0, rng, SensorSettings(),
                           SLIP).log
    cal = calibrate([cal_log], NOMINAL, EstimationOptions(model="shared")).calibration
    consider = OdometryConfig.from_calibration(cal)
    assert consider.param_cov is not None
    chol = np.linalg.cholesky(consider.param_cov)
    logs, truths, true_cfgs = [], [], []
    for i in range(50):
        r = np.random.default_rng(7000 + i)
        p = consider.params + chol @ r.standard_normal(chol.shape[0])
        robot = cal.robot.with_params(consider.param_model, p)
        res = simulate_run(NOMINAL, robot, exciting(r, 90.0), 90.0, r, SensorSettings(), SLIP)
        logs.append(res.log)
        truths.append(res.truth_enc_pose)
        true_cfgs.append(OdometryConfig.for_robot(robot))
    return cal, consider, logs, truths, true_cfgs


def _interval(runs: int = 50) -> tuple[float, float]:
    lo, hi = chi2.ppf([0.025, 0.975], 3 * runs) / runs
    return float(lo), float(hi)


def test_nees_is_consistent_with_the_true_robots(monte_carlo):
    _, _, logs, truths, true_cfgs = monte_carlo
    lo, hi = _interval(len(logs))
    nees = _mean_nees(run_batch(logs, true_cfgs), truths)
    # measured: 3.14, 2.89, 2.74 in [2.36, 3.72]
    assert all(lo <= v <= hi for v in nees), (nees, lo, hi)


def test_nees_is_consistent_with_the_consider_treatment(monte_carlo):
    _, consider, logs, truths, _ = monte_carlo
    lo, hi = _interval(len(logs))
    nees = _mean_nees(run_batch(logs, consider), truths)
    # measured: 2.60, 3.18, 3.11 in [2.36, 3.72]
    assert all(lo <= v <= hi for v in nees), (nees, lo, hi)


def test_nees_without_the_consider_treatment_is_overconfident(monte_carlo):
    cal, _, logs, truths, _ = monte_carlo
    _, hi = _interval(len(logs))
    nees = _mean_nees(run_batch(logs, OdometryConfig.from_calibration(cal, consider=False)),
                      truths)
    # measured: 12.8, 14.4, 12.2, above 3.72
    assert all(v > hi for v in nees), (nees, hi)


def test_gating_halves_the_heading_error_under_bursty_slip():
    """5 % bursts (std of the burst's relative slip, 0.3 s long, one wheel each, 0.5/s)."""
    bursts = SlipSettings(slip_sigma=0.01, burst_rate_hz=0.5, burst_duration_s=0.3,
                          burst_slip_sigma=0.05)
    rng = np.random.default_rng(11)
    truth = draw_truth(NOMINAL, rng).robot
    logs, truths = [], []
    for i in range(6):
        r = np.random.default_rng(300 + i)
        res = simulate_run(NOMINAL, truth, exciting(r, 60.0), 60.0, r,
                           SensorSettings(gyro=GyroSettings()), bursts)
        logs.append(res.log)
        truths.append(res.truth_enc_pose)
    rms = {}
    events = {}
    for gate in (True, False):
        runs = run_batch(logs, OdometryConfig.for_robot(truth, gyro=GyroNoise(), gate=gate))
        err = [se2.wrap_angle(run.track.pose[:, 2] - tp[:, 2]) for run, tp in
               zip(runs, truths, strict=True)]
        rms[gate] = float(np.sqrt(np.mean(np.concatenate(err) ** 2)))
        events[gate] = sum(len(run.summary.slip_events) for run in runs)
    # measured: RMS heading error 4.5 mrad gated, 26.2 mrad without (5.8x); 178 slip events in
    # the 6 runs (about 30 bursts each)
    assert rms[True] <= 0.5 * rms[False], rms
    assert events[False] == 0 and events[True] >= 6 * 10, events
