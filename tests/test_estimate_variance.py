"""Variance-component noise estimation: the block-tridiagonal algebra, recovery of planted slip and
mocap noise on simulated logs, and the calibration file's ``noise`` section.

The grid is the issue's (0.5 %, 1 %, 2 % slip per 1 ms x 0.5, 2 mm mocap), on 90 s logs of
brisk motion with the estimation at the true calibration (the fit itself is covered by
``test_estimate.py``); one scenario goes through :func:`calibrate` end to end.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from calib.cli.main import main
from calib.errors import EstimationError
from calib.estimate import EstimationOptions, calibrate
from calib.estimate.noise import NoiseModel
from calib.estimate.problem import prepare_runs
from calib.estimate.variance import _tridiagonal, estimate_noise
from calib.robot import Robot
from sim.kinematic import SlipSettings
from sim.sensors import MocapSettings, SensorSettings, simulate_run
from sim.trajectories import exciting
from sim.validation import shared_truth

NOMINAL = Robot.nominal_omr4()
YAW_DEG = 0.1


def _logs(slip: float, mocap_mm: float, duration_s: float, seed: int, n_runs: int = 1):
    rng = np.random.default_rng(seed)
    truth = shared_truth(NOMINAL, rng)
    sensors = SensorSettings(mocap=MocapSettings(sigma_pos_m=mocap_mm * 1e-3,
                                                 sigma_yaw_deg=YAW_DEG))
    logs = []
    for k in range(n_runs):
        # A brisk motion (1 m/s, 3 rad/s): slip shows in proportion to the wheel rotation.
        motion = exciting(rng, duration_s=duration_s, max_speed_mps=1.0, max_yaw_rate_radps=3.0,
                          max_accel_mps2=3.0)
        logs.append(simulate_run(NOMINAL, truth, motion, duration_s, rng, sensors,
                                 SlipSettings(slip_sigma=slip), name=f"sim{k}").log)
    return truth, logs


def _log(slip: float, mocap_mm: float, duration_s: float, seed: int):
    truth, logs = _logs(slip, mocap_mm, duration_s, seed)
    return truth, logs[0]


#: Runs of 90 s per grid point. The slip is seen where its random walk rises above the mocap
#: noise, so its information grows with slip^2 / mocap^2 and the log length: 0.5 % slip under
#: 2 mm mocap gets three runs (one 90 s run leaves its estimate about 20 % uncertain).
RUNS = {(0.005, 2.0): 3}


def test_tridiagonal_solve_and_selected_inverse_match_dense():
    rng = np.random.default_rng(3)
    m = 7
    a = rng.normal(size=(3 * m, 3 * m)) * np.kron(np.eye(m) + np.eye(m, k=1) + np.eye(m, k=-1),
                                                 np.ones((3, 3)))
    n = a @ a.T + 0.1 * np.eye(3 * m)  # SPD, block pentadiagonal: keep the tridiagonal part
    band = np.kron(np.eye(m) + np.eye(m, k=1) + np.eye(m, k=-1), np.ones((3, 3)))
    n = n * band + 5.0 * np.eye(3 * m)
    assert np.all(np.linalg.eigvalsh(n) > 0)
    diag = np.stack([n[3 * i:3 * i + 3, 3 * i:3 * i + 3] for i in range(m)])
    off = np.stack([n[3 * i:3 * i + 3, 3 * i + 3:3 * i + 6] for i in range(m - 1)])
    g = rng.normal(size=(m, 3))
    x, sig, sig_off = _tridiagonal(diag, off, g)
    inv = np.linalg.inv(n)
    np.testing.assert_allclose(x.ravel(), np.linalg.solve(n, g.ravel()), rtol=1e-10, atol=1e-12)
    for i in range(m):
        np.testing.assert_allclose(sig[i], inv[3 * i:3 * i + 3, 3 * i:3 * i + 3], atol=1e-12)
    for i in range(m - 1):
        np.testing.assert_allclose(sig_off[i], inv[3 * i:3 * i + 3, 3 * i + 3:3 * i + 6],
                                   atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("slip", [0.005, 0.01, 0.02])
@pytest.mark.parametrize("mocap_mm", [0.5, 2.0])
def test_recovers_planted_noise_levels_within_25_percent(slip, mocap_mm):
    truth, logs = _logs(slip, mocap_mm, 90.0, seed=int(slip * 1e4 + mocap_mm * 10),
                        n_runs=RUNS.get((slip, mocap_mm), 1))
    opt = EstimationOptions()
    runs, layout = prepare_runs(logs, truth, opt)
    # Start away from the truth (the default levels) so the iteration has to move. The
    # simulated wheels have the slip alone: the walk's class is held at zero here (its
    # recovery beside the slip is tests/test_wheel_walk.py's).
    est = estimate_noise(runs, layout, truth.params("shared"), NOMINAL.beta, NoiseModel(),
                         max_iterations=40, tol=1e-3, walk=False)
    assert est.converged
    n = est.noise
    ratios = (n.slip_sigma / slip, n.sigma_pos_m * 1e3 / mocap_mm, n.sigma_yaw_deg / YAW_DEG)
    assert all(abs(r - 1.0) < 0.25 for r in ratios), ratios
    # At the fixed point every class's chi^2 equals its redundancy.
    for c in est.chi2:
        assert est.chi2[c] == pytest.approx(est.redundancy[c], rel=0.02)


def test_calibrate_writes_the_estimated_noise_section_and_flags_fix_it():
    _, log = _log(0.02, 0.5, 40.0, seed=11)
    result = calibrate([log], NOMINAL, EstimationOptions(), "graph")
    sec = result.calibration.to_dict()["noise"]
    assert sec["estimated"] is True
    assert abs(sec["slip"] / 0.02 - 1) < 0.3
    assert abs(sec["mocap_sigma_mm"] / 0.5 - 1) < 0.1
    assert abs(sec["mocap_sigma_deg"] / YAW_DEG - 1) < 0.1
    given = EstimationOptions(noise=NoiseModel(1e-3, 0.2, 0.03), estimate_noise=False)
    fixed = calibrate([log], NOMINAL, given, "graph").calibration.to_dict()["noise"]
    assert fixed == {"slip": 0.03, "wheel_walk": 0.0, "mocap_sigma_mm": pytest.approx(1.0),
                     "mocap_sigma_deg": 0.2, "stamp_jitter_ms": 0.0, "estimated": False}


def test_rejects_non_positive_start_levels():
    truth, log = _log(0.01, 0.5, 10.0, seed=2)
    runs, layout = prepare_runs([log], truth, EstimationOptions())
    with pytest.raises(EstimationError, match="positive start"):
        estimate_noise(runs, layout, truth.params("shared"), NOMINAL.beta,
                       NoiseModel(slip_sigma=0.0))


def test_cli_estimates_noise_unless_a_noise_flag_is_given(tmp_path):
    log = tmp_path / "run.mcap"
    assert main(["simulate", "--robot", "omr4", "--duration", "30", "--seed", "4",
                 "-o", str(log), "--quiet"]) == 0
    est, fixed = tmp_path / "est.yaml", tmp_path / "fixed.yaml"
    assert main(["calibrate", str(log), "--robot", "omr4", "-o", str(est), "--quiet"]) == 0
    noise = yaml.safe_load(est.read_text())["noise"]
    assert noise["estimated"] is True and set(noise) == {"slip", "wheel_walk", "mocap_sigma_mm",
                                                         "mocap_sigma_deg", "stamp_jitter_ms",
                                                         "estimated"}
    # The default value given explicitly still counts as given.
    assert main(["calibrate", str(log), "--robot", "omr4", "-o", str(fixed), "--quiet",
                 "--mocap-sigma-mm", "0.5"]) == 0
    noise = yaml.safe_load(fixed.read_text())["noise"]
    assert noise == {"slip": 0.01, "wheel_walk": 0.0, "mocap_sigma_mm": 0.5,
                     "mocap_sigma_deg": 0.1, "stamp_jitter_ms": 0.0, "estimated": False}
