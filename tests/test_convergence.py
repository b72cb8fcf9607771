"""The graph back end converges under model mismatch: noise scaled to the data, floored.

On real OptiOdom sessions the residuals are several times larger than the configured noise; the
graph scales its noise levels by the residuals' variance factor between re-linearisations
(:func:`calib.estimate.graph.scaled_noise`), never below the configured ones, and its stop test
compares the calibration step with the standard deviation the data support. The ``lsq`` back
end stops on the same step test (scipy's ``callback``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calib.estimate import EstimationOptions, SolverParams, api, calibrate, graph
from calib.estimate.api import initial_guess
from calib.estimate.lsq import Objective, _Projected, least_squares_pass
from calib.estimate.noise import NoiseModel, residual_scale, scaled_noise
from calib.estimate.problem import prepare_runs
from calib.io import read_logs, read_optiodom_robot
from calib.robot import Robot
from sim.kinematic import SlipSettings
from sim.plan import PlanNoise, plan_fixes, robot_limits
from sim.sensors import MocapSettings, SensorSettings, simulate_run
from sim.trajectories import exciting
from sim.validation import shared_truth, standard_scenario

NOMINAL = Robot.nominal_omr4()
#: The cheapest shared session (4 runs, 5930 mocap samples).
SESSION = "circular/221220201643"
#: Iterations the session may take (measured: 20; all five sessions 17-28; the limit is 100).
MAX_ITERATIONS = 40


@pytest.fixture(scope="module")
def session(optiodom_dir: Path):
    folder = optiodom_dir / SESSION
    robot = read_optiodom_robot(folder)
    logs = read_logs([folder], robot)
    return robot, logs, calibrate(logs, robot, EstimationOptions(marker_offset=True))


def test_a_real_session_converges_with_the_default_noise(session) -> None:
    _, _, result = session
    sol = result.solution
    assert sol.status == "converged", sol.message
    assert sol.iterations <= MAX_ITERATIONS
    assert result.reliable, result.messages
    # The fit ran at the levels the residuals show, each class from its own residuals
    # (variance components): the walk the real wheels have, and the slip and the mocap far
    # from the configured levels; its noise section is those levels.
    used, floor = sol.extra["noise"], NoiseModel()
    assert used != floor
    assert used.wheel_walk > 0.01
    section = result.calibration.noise
    assert section is not None and section.estimated
    assert section.wheel_walk == pytest.approx(used.wheel_walk, rel=0.1)
    assert 0.3 < sol.variance_factor < 1.5
    assert sol.outlier_fraction < 0.3


def test_the_fixed_levels_are_kept_when_noise_estimation_is_off(session) -> None:
    robot, logs, _ = session
    fixed = EstimationOptions(marker_offset=True, estimate_noise=False,
                              solver=replace(EstimationOptions().solver, max_iterations=5))
    sol = calibrate(logs, robot, fixed).solution
    assert sol.extra["noise"] == NoiseModel()


def _log(slip: float, mocap_mm: float, seed: int, duration_s: float = 20.0):
    rng = np.random.default_rng(seed)
    truth = shared_truth(NOMINAL, rng)
    sensors = SensorSettings(mocap=MocapSettings(sigma_pos_m=mocap_mm * 1e-3))
    motion = exciting(rng, duration_s=duration_s, max_speed_mps=1.0, max_yaw_rate_radps=3.0,
                      max_accel_mps2=3.0)
    return truth, simulate_run(NOMINAL, truth, motion, duration_s, rng, sensors,
                               SlipSettings(slip_sigma=slip)).log


def test_residual_scale_is_one_for_the_model_and_ignores_outliers() -> None:
    rng = np.random.default_rng(5)
    share = 0.5
    s2 = share * rng.chisquare(3, size=20_000)
    assert residual_scale(np.sqrt(s2), 3.0, share) == pytest.approx(1.0, abs=0.02)
    assert residual_scale(np.sqrt(s2), np.inf, share) == pytest.approx(1.0, abs=0.02)
    assert residual_scale(np.sqrt(4.0 * s2), 3.0, share) == pytest.approx(2.0, rel=0.02)
    # 1 % glitches at 100 sigma: the truncated scale barely moves, the plain one triples.
    glitchy = s2.copy()
    glitchy[::100] = 1e4
    assert residual_scale(np.sqrt(glitchy), 3.0, share) == pytest.approx(1.0, abs=0.05)
    assert residual_scale(np.sqrt(glitchy), np.inf, share) > 3.0


def test_scaled_noise_keeps_the_floor_and_scales_all_levels_alike() -> None:
    floor = NoiseModel()
    high = replace(floor, slip_sigma=0.04, sigma_pos_m=2e-3, sigma_yaw_deg=0.4)
    # Residuals at 4x the floor with half the expected scale: 2x the floor.
    half = scaled_noise(high, floor, 0.5, 10_000)
    assert (half.slip_sigma, half.sigma_pos_m, half.sigma_yaw_deg) == pytest.approx(
        (0.02, 1e-3, 0.2))
    # Never below the floor, and within 3 std of it (sqrt(2 / dof) = 1.4 % in variance):
    # the floor itself.
    assert scaled_noise(high, floor, 0.1, 10_000) == floor
    assert scaled_noise(floor, floor, 1.02, 10_000) == floor
    up = scaled_noise(floor, floor, 2.0, 10_000)
    assert (up.slip_sigma, up.sigma_pos_m, up.sigma_yaw_deg) == pytest.approx(
        (0.02, 1e-3, 0.2))


def test_scaled_noise_with_a_slip_free_configuration() -> None:
    # A noise model without slip (a library user's slip-free simulation) scales its mocap
    # levels; slip stays 0 (the factor came from slip alone: a ZeroDivisionError).
    floor = NoiseModel(slip_sigma=0.0)
    up = scaled_noise(floor, floor, 2.0, 10_000)
    assert (up.slip_sigma, up.sigma_pos_m, up.sigma_yaw_deg) == pytest.approx((0.0, 1e-3, 0.2))
    assert scaled_noise(up, floor, 0.5, 10_000) == floor


def test_noise_below_the_configured_levels_is_estimated_and_covered() -> None:
    # Simulated slip 0.2 % and mocap 0.2 mm under the configured 1 % and 0.5 mm: the
    # configured levels are no floor for the variance components (the real robot's mocap is
    # below them), so the fit runs at the levels the data show and its std covers the error.
    truth, log = _log(0.002, 0.2, seed=21)
    options = EstimationOptions()
    sol = calibrate([log], NOMINAL, options).solution
    assert sol.status == "converged"
    used = sol.extra["noise"]
    assert used != options.noise
    assert 0.15e-3 < used.sigma_pos_m < 0.25e-3, used
    err = (sol.p - truth.params("shared")) / np.sqrt(np.diag(sol.covariance))
    assert np.all(np.abs(err) < 3.0), err


def test_noise_above_the_configured_levels_is_scaled_and_covered() -> None:
    # Simulated slip 5 % and mocap 2.5 mm against the configured 1 % and 0.5 mm: the fit
    # scales the levels up about fivefold and the planted parameters lie within 3 reported std.
    truth, log = _log(0.05, 2.5, seed=22)
    sol = calibrate([log], NOMINAL, EstimationOptions()).solution
    assert sol.status == "converged"
    used = sol.extra["noise"]
    assert 3.5 < used.slip_sigma / 0.01 < 6.5, used
    assert 0.7 < sol.variance_factor < 1.3
    err = (sol.p - truth.params("shared")) / np.sqrt(np.diag(sol.covariance))
    assert np.all(np.abs(err) < 3.0), err


@pytest.fixture(scope="module")
def clean30():
    _, truth, res = standard_scenario(3, duration_s=30.0)
    return truth, res.log


def test_lsq_stops_on_the_step_test_at_the_full_precision_answer(clean30) -> None:
    # One Huber pass from the linear start, with and without the step test (scipy's
    # tolerances alone, the former behaviour): the same calibration within 0.05 std, in
    # fewer trial steps, and scipy's status -2 (stopped by the callback) is "converged".
    _, log = clean30
    options = EstimationOptions(loss="huber")
    runs, layout = prepare_runs([log], NOMINAL, options)
    p0 = initial_guess(runs, layout, NOMINAL, options.window_s)
    out = []
    for n_eliminated in (3 * sum(r.gt_t.size for r in runs), None):
        obj = Objective(runs, layout, p0, NOMINAL.beta, options)
        proj = _Projected(obj, obj.initial(p0), options)
        out.append(least_squares_pass(proj.fun, proj.jac, p0, "huber", options, 100,
                                      n_eliminated=n_eliminated))
    (fast, n_fast, st_fast), (full, n_full, st_full) = out
    assert (fast.status, st_fast, st_full) == (-2, "converged", "converged")
    assert n_fast < n_full
    sol = calibrate([log], NOMINAL, EstimationOptions(), "lsq").solution
    assert sol.status == "converged" and sol.success
    sd = np.sqrt(np.diag(sol.covariance))
    assert np.all(np.abs(fast.x - full.x) < 0.05 * sd), (fast.x - full.x) / sd


def test_lsq_out_of_passes_before_the_final_loss_is_not_converged(clean30) -> None:
    _, log = clean30
    one = EstimationOptions(solver=SolverParams(max_passes=1))  # Huber only, Cauchy never
    sol = calibrate([log], NOMINAL, one, "lsq").solution
    assert sol.status == "max-iterations" and not sol.success
    assert "pass limit" in sol.message


def test_graphs_with_two_poses_per_run_solve_in_metres(monkeypatch) -> None:
    # Six open runs between start and end fixes, the plan search's 41 candidates: with the
    # calibration variable unscaled (lengths in metres, whitened columns 1e2-1e4 times the
    # skews'), GTSAM called 14 of these well-posed systems indeterminate.
    calls, failures = [], []
    inner = graph.marginal_covariance

    def counted(*args, **kwargs):
        calls.append(1)
        try:
            return inner(*args, **kwargs)
        except RuntimeError:
            failures.append(1)
            raise

    # sim.plan's fixes bound is calibrate's cramer_rao_bound, which calls it from the api.
    monkeypatch.setattr(api, "marginal_covariance", counted)
    limits = robot_limits(NOMINAL, max_extent_m=1.5)
    plan = plan_fixes(NOMINAL, 6, 20.0, limits, PlanNoise(), np.random.default_rng(3),
                      max_evals=40)
    assert len(calls) > 30 and not failures
    assert np.all(np.isfinite(plan.std)) and np.all(plan.std > 0)
