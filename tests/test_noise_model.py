"""The estimators' noise model against what the simulator does (calib.estimate.noise).

The count errors of a quantised encoder telescope: over any stretch of increments their sum is
the difference of the two end counts' errors, not a sum of independent ones. The odometry noise
model therefore keeps only a small share of the white ``q^2/6`` per increment (the pose variables
absorb the rest). These tests pin it where it matters for the calibration, at long time scales:
the spread of the odometry residuals at the true robot and the true poses, summed over blocks of
windows, is what the model predicts, and the white-count model predicts several times too much
when slip is small.
"""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimate import EstimationOptions
from calib.estimate.noise import (
    QUANTISATION_SHARE,
    NoiseModel,
    increment_variances,
    window_covariance,
)
from calib.estimate.problem import prepare_runs
from calib.estimate.residuals import body_increments, odometry_terms, window_prediction
from calib.robot import Robot
from calib.types import Array
from sim.sensors import SimResult, simulate_run
from sim.trajectories import make_trajectory
from sim.validation import Scenario, draw_robot, robot_seed, scenario_sensors

NOMINAL = Robot.nominal_omr4()


def simulate(scenario: Scenario, index: int) -> tuple[Robot, SimResult]:
    """Robot ``index`` of a scenario (seed 7): its true robot and calibration run."""
    truth_rng, traj_rng, sim_rng, _ = (np.random.default_rng(s)
                                       for s in robot_seed(7, index).spawn(4))
    truth = draw_robot(scenario, NOMINAL, truth_rng)
    sensors, slip = scenario_sensors(scenario)
    run = simulate_run(NOMINAL, truth, make_trajectory(scenario.trajectory, scenario.duration_s,
                                                       traj_rng),
                       scenario.duration_s, sim_rng, sensors, slip)
    return truth.robot, run


def block_sums(scenario: Scenario, robots: int, block: int,
               shares: tuple[float, ...]) -> tuple[Array, dict[float, Array]]:
    """Odometry residuals at the truth summed over blocks of ``block`` windows (world frame).

    Returns
    -------
    squares : ndarray, shape (3,)
        Mean square of the block sums (x, y in m^2, yaw in rad^2).
    predicted : dict of float to ndarray, shape (3,)
        For each quantisation share, the mean of the model's variance of a block sum.
    """
    noise = scenario.noise_model()
    sums, pred = [], {s: [] for s in shares}
    for i in range(robots):
        truth, sim = simulate(scenario, i)
        runs, layout = prepare_runs([sim.log], truth, EstimationOptions(noise=noise))
        run = runs[0]
        true_pose = sim.truth_pose[np.isin(sim.log.gt_t, run.gt_t)].copy()
        true_pose[:, 2] = np.unwrap(true_pose[:, 2])
        p = truth.params("shared")
        terms = odometry_terms(run, 0, layout, p, true_pose, truth.beta, noise)
        heading = true_pose[terms.ia, 2]
        rot = np.zeros((heading.size, 3, 3))
        rot[:, 0, 0] = rot[:, 1, 1] = np.cos(heading)
        rot[:, 1, 0] = np.sin(heading)
        rot[:, 0, 1] = -rot[:, 1, 0]
        rot[:, 2, 2] = 1.0
        n = heading.size // block * block
        e_world = np.einsum("wab,wb->wa", rot, terms.e)[:n]
        sums.append(e_world.reshape(-1, block, 3).sum(axis=1))
        g = run.grid()
        xi, dxi, fmat = body_increments(layout.model, p, truth.beta, g.phi)
        _, _, jj = window_prediction(xi, dxi, g.win, g.n_windows)
        for share in shares:
            var = increment_variances(g.phi, g.dt, run.ticks_per_rev, noise, share)
            cov = rot @ window_covariance(jj, fmat, var, g.win, g.n_windows) \
                @ rot.transpose(0, 2, 1)
            pred[share].append(np.diagonal(cov[:n].reshape(-1, block, 3, 3).sum(axis=1),
                                           axis1=1, axis2=2))
    squares = np.mean(np.concatenate(sums) ** 2, axis=0)
    return squares, {s: np.mean(np.concatenate(v), axis=0) for s, v in pred.items()}


def test_simulated_count_errors_telescope() -> None:
    """Whatever the stretch, the count error of a sum of increments is under two counts."""
    scenario = Scenario(duration_s=10.0, slip_sigma=0.0)
    truth, sim = simulate(scenario, 0)
    q = 2.0 * np.pi / truth.ticks_per_rev
    counted = sim.log.ticks * truth.encoder_sign * q
    err = counted - (sim.true_angle - sim.true_angle[0])
    for lag in (1, 10, 100, 900):
        window_err = err[lag:] - err[:-lag]
        assert np.all(np.abs(window_err) < 2 * q)
        # one difference of two independent uniform errors: q^2/6, whatever the length
        assert np.var(window_err) == pytest.approx(q**2 / 6.0, rel=0.15)


def test_increment_variance_keeps_a_share_of_the_count_variance() -> None:
    phi = np.array([[0.0, 0.01, -0.02]])
    dt = np.array([0.01])
    noise = NoiseModel(slip_sigma=0.01, slip_tau_s=1e-3)
    q = 2.0 * np.pi / 28000
    var = increment_variances(phi, dt, 28000, noise)
    np.testing.assert_allclose(var, QUANTISATION_SHARE * q**2 / 6 + 1e-4 * phi**2 * 0.1)
    assert 0 < QUANTISATION_SHARE <= 0.05
    white = increment_variances(phi, dt, 28000, noise, quantisation_share=1.0)
    np.testing.assert_allclose(white - var, (1 - QUANTISATION_SHARE) * q**2 / 6)


@pytest.fixture(scope="module")
def low_slip() -> tuple[Array, dict[float, Array]]:
    """0.3 % slip, 20 s runs: tick quantisation is most of the white-count model's variance."""
    return block_sums(Scenario(duration_s=20.0, slip_sigma=0.003), 6, 50, (QUANTISATION_SHARE,
                                                                          1.0))


@pytest.fixture(scope="module")
def standard() -> tuple[Array, dict[float, Array]]:
    """The standard scenario (1 % slip, 60 s runs)."""
    return block_sums(Scenario(), 6, 100, (QUANTISATION_SHARE,))


def test_model_predicts_the_long_time_scale_spread_under_low_slip(low_slip) -> None:
    squares, predicted = low_slip
    ratio = squares / predicted[QUANTISATION_SHARE]
    # 6 runs of 40 blocks of 0.5 s: relative sampling spread of a mean square about 0.09
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio
    # the white-count model would have predicted 3-5x the spread
    white = squares / predicted[1.0]
    assert np.all(white < 0.5), white


def test_model_predicts_the_long_time_scale_spread_in_the_standard_scenario(standard) -> None:
    squares, predicted = standard
    ratio = squares / predicted[QUANTISATION_SHARE]
    # 6 runs of 60 blocks of 1 s: sampling spread about 0.07
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
