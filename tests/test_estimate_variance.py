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
from calib.estimate.blocks import inverse_cholesky, spd_inverse, window_sum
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



def _random_chains(rng: np.random.Generator, lengths: list[int]) -> np.ndarray:
    """A random SPD block-tridiagonal matrix (3x3 blocks), chains of ``lengths`` side by side
    (zero blocks between them), badly scaled like poses in m and rad."""
    m = sum(lengths)
    # N = L L^T with L block lower bidiagonal is block-tridiagonal and SPD.
    low = np.zeros((3 * m, 3 * m))
    for i in range(m):
        low[3 * i:3 * i + 3, 3 * i:3 * i + 3] = np.tril(rng.normal(size=(3, 3)), -1) + np.diag(
            rng.uniform(1.0, 2.0, size=3))
        if i:
            low[3 * i:3 * i + 3, 3 * i - 3:3 * i] = 0.4 * rng.normal(size=(3, 3))
    for c in np.cumsum(lengths)[:-1]:  # no coupling between chains
        low[3 * c:3 * c + 3, 3 * c - 3:3 * c] = 0.0
    scale = np.tile([1e3, 1e3, 1.0], m)
    n = (low @ low.T) * np.outer(scale, scale)
    assert np.all(np.linalg.eigvalsh(n) > 0)
    return n


@pytest.mark.parametrize("lengths", [[1], [2], [3], [4], [5], [8], [9], [31], [32], [33],
                                     [1, 1], [7, 1, 12], [16, 2, 5, 1, 40]])
def test_cyclic_reduction_selected_inverse_matches_dense_inverse(lengths):
    # The vectorised (cyclic-reduction) solve and selected inverse against np.linalg.inv of
    # the dense matrix, on random SPD block-tridiagonal matrices of odd and even sizes and on
    # several chains side by side (the runs of estimate_noise).
    rng = np.random.default_rng(sum(lengths) * 7 + len(lengths))
    n = _random_chains(rng, lengths)
    m = n.shape[0] // 3
    diag = np.stack([n[3 * i:3 * i + 3, 3 * i:3 * i + 3] for i in range(m)])
    off = np.array([n[3 * i:3 * i + 3, 3 * i + 3:3 * i + 6] for i in range(m - 1)]
                   ).reshape(m - 1, 3, 3)
    g = rng.normal(size=(m, 3))
    x, sig, sig_off = _tridiagonal(diag, off, g)
    inv = np.linalg.inv(n)
    np.testing.assert_allclose(x.ravel(), inv @ g.ravel(), rtol=1e-9,
                               atol=1e-12 * np.abs(inv @ g.ravel()).max())
    for i in range(m):
        blk = inv[3 * i:3 * i + 3, 3 * i:3 * i + 3]
        np.testing.assert_allclose(sig[i], blk, rtol=1e-9, atol=1e-12 * np.abs(blk).max())
    for i in range(m - 1):
        blk = inv[3 * i:3 * i + 3, 3 * i + 3:3 * i + 6]
        big = np.abs(inv[3 * i:3 * i + 6, 3 * i:3 * i + 6]).max()
        np.testing.assert_allclose(sig_off[i], blk, rtol=1e-9, atol=1e-12 * big)
    ends = np.cumsum(lengths)[:-1] - 1  # between chains the inverse's block is exactly zero
    assert np.all(sig_off[ends] == 0.0)


def test_blocks_inverse_and_whitening_match_numpy():
    rng = np.random.default_rng(11)
    a = rng.normal(size=(500, 3, 3))
    scale = np.array([1e-3, 1e-3, 1e-1])
    cov = (a @ a.transpose(0, 2, 1) + 1e-4 * np.eye(3)) * np.outer(scale, scale)
    ref_inv = np.linalg.inv(cov)
    big = np.abs(ref_inv).max(axis=(1, 2))[:, None, None]
    assert np.all(np.abs(spd_inverse(cov) - ref_inv) <= 1e-9 * big)
    ref_w = np.linalg.solve(np.linalg.cholesky(cov), np.broadcast_to(np.eye(3), cov.shape))
    big = np.abs(ref_w).max(axis=(1, 2))[:, None, None]
    assert np.all(np.abs(inverse_cholesky(cov) - ref_w) <= 1e-9 * big)
    cov4 = np.eye(4)[None] * 2.0  # other sizes: numpy's routines
    np.testing.assert_allclose(spd_inverse(cov4), np.eye(4)[None] / 2.0)
    np.testing.assert_allclose(inverse_cholesky(cov4), np.eye(4)[None] / np.sqrt(2.0))
    bad = cov.copy()
    bad[7] = -bad[7]
    with pytest.raises(np.linalg.LinAlgError):
        spd_inverse(bad)
    with pytest.raises(np.linalg.LinAlgError):
        inverse_cholesky(bad)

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


def test_window_sum_matches_add_at():
    rng = np.random.default_rng(5)
    for win in (np.arange(6), np.array([0, 0, 1, 3, 3, 3, 5]), np.array([2, 2]),
                np.zeros(0, dtype=int)):
        v = rng.normal(size=(win.size, 3, 2))
        ref = np.zeros((6, 3, 2))
        np.add.at(ref, win, v)
        np.testing.assert_allclose(window_sum(v, win, 6), ref, rtol=1e-14, atol=1e-15)
