"""Robustness and consistency: slip bursts, mocap glitches, a bad run, longer runs with 5 % slip."""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimate import EstimationOptions, NoiseModel, calibrate
from calib.robot import Robot
from sim.kinematic import SlipSettings
from sim.sensors import MocapSettings, SensorSettings, simulate_run
from sim.trajectories import exciting
from sim.validation import naive_fit
from sim.validation import shared_truth as _shared_truth

NOMINAL = Robot.nominal_omr4()


def shared_truth(rng: np.random.Generator) -> Robot:
    return _shared_truth(NOMINAL, rng)


@pytest.mark.xfail(strict=True, reason=(
    "the variance components are not robust: with the noise estimated from the residuals the "
    "glitches raise the levels until no odometry span is set aside; open in issue 16"))
def test_glitches_and_a_bad_run_are_downweighted_and_listed():
    rng = np.random.default_rng(11)
    truth = shared_truth(rng)
    glitchy = SensorSettings(mocap=MocapSettings(outlier_prob=0.01, dropout_prob=0.02))
    sims = []
    for k in range(3):
        slip = SlipSettings(slip_sigma=0.01, burst_rate_hz=0.1, burst_slip_sigma=0.05)
        sims.append(simulate_run(NOMINAL, truth, exciting(rng, duration_s=20.0), 20.0, rng,
                                 glitchy, slip, name=f"good_{k}"))
    # A bad run: its mocap clock lags by 40 ms, a systematic error no noise model covers.
    late = SensorSettings(mocap=MocapSettings(outlier_prob=0.01, latency_s=0.04))
    sims.append(simulate_run(NOMINAL, truth, exciting(rng, duration_s=20.0), 20.0, rng,
                             late, SlipSettings(slip_sigma=0.01), name="bad"))
    runs = [s.log for s in sims]
    result = calibrate(runs, NOMINAL, EstimationOptions(), "graph")
    sol = result.solution
    assert sol.success, sol.message
    assert sol.downweighted_runs == ("bad",)
    fit = result.calibration.fit
    assert fit["downweighted_runs"] == ["bad"]
    # The planted mocap glitches are found and listed.
    for sim in sims[:3]:
        planted = int(sim.outlier.sum())
        found = fit["outliers"][sim.log.name]["mocap_outliers"]
        assert planted > 0 and found >= 0.8 * planted, (planted, found)
        listed = fit["outliers"][sim.log.name]["mocap_outlier_stamps_s"]
        assert set(np.round(listed, 6)) <= set(np.round(sim.log.gt_t, 6))
    assert any(o["odometry_spans_s"] for o in fit["outliers"].values())
    # The robust fit is far better than plain least squares on the same data.
    plain = calibrate(runs, NOMINAL, EstimationOptions(robust_k=np.inf), "graph").solution
    scale = np.array([1.0, 1.0, 1.0, 1 / 0.04, 1 / 0.2])  # rad, relative r and L
    err = np.linalg.norm((sol.p - truth.params("shared")) * scale)
    err_plain = np.linalg.norm((plain.p - truth.params("shared")) * scale)
    assert err < 0.5 * err_plain, (err, err_plain)


@pytest.mark.slow
def test_longer_runs_lower_the_error_with_five_percent_slip():
    opts = EstimationOptions(noise=NoiseModel(slip_sigma=0.05))
    errs: dict[float, list[np.ndarray]] = {20.0: [], 80.0: []}
    stds: dict[float, list[np.ndarray]] = {20.0: [], 80.0: []}
    naive: dict[float, list[np.ndarray]] = {20.0: [], 80.0: []}
    for seed in range(5):
        for duration in errs:
            rng = np.random.default_rng(seed)
            truth = shared_truth(rng)
            res = simulate_run(NOMINAL, truth, exciting(rng, duration_s=duration), duration,
                               rng, SensorSettings(), SlipSettings(slip_sigma=0.05))
            sol = calibrate([res.log], NOMINAL, opts, "graph").solution
            errs[duration].append((sol.p - truth.params("shared")) * [1, 1, 1, 1e3, 1e3])
            stds[duration].append(np.sqrt(np.diag(sol.covariance)))
            naive[duration].append((naive_fit(res.log, NOMINAL) - truth.params("shared"))
                                   * [1, 1, 1, 1e3, 1e3])
    rmse = {d: np.sqrt(np.mean(np.square(e), axis=0)) for d, e in errs.items()}
    # Four times the data: the error shrinks (about halves); it never grows.
    assert np.linalg.norm(rmse[80.0]) < 0.8 * np.linalg.norm(rmse[20.0])
    ratio = np.mean(stds[80.0], axis=0) / np.mean(stds[20.0], axis=0)
    assert np.all((ratio > 0.35) & (ratio < 0.65)), ratio
    # The naive whole-path fit is far worse and gains much less from the longer runs
    # (benchmarks/bench_slip.py shows it getting worse over 30, 60, 120 s).
    rmse_naive = {d: np.sqrt(np.mean(np.square(e), axis=0)) for d, e in naive.items()}
    g20, g80 = np.linalg.norm(rmse[20.0]), np.linalg.norm(rmse[80.0])
    n20, n80 = np.linalg.norm(rmse_naive[20.0]), np.linalg.norm(rmse_naive[80.0])
    assert n80 > 3 * g80
    assert g20 / g80 > n20 / n80

