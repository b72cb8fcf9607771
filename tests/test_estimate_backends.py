"""The contract every back end keeps: registry, options, iteration count, robust loss schedule."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import InputError
from calib.estimate import (
    BACKENDS,
    ESTIMATORS,
    EstimationOptions,
    SolverParams,
    calibrate,
)
from calib.robot import Robot
from calib.types import ESTIMATOR_NAMES
from sim.kinematic import SlipSettings
from sim.sensors import MocapSettings, SensorSettings, simulate_run
from sim.trajectories import exciting
from sim.validation import shared_truth, standard_scenario

NOMINAL = Robot.nominal_omr4()
SCALE = np.array([1.0, 1.0, 1.0, 1 / 0.04, 1 / 0.2])  # rad, relative r and L


@pytest.fixture(scope="module")
def clean():
    _, truth, res = standard_scenario(3, duration_s=15.0)
    return truth, res.log


@pytest.fixture(scope="module")
def glitchy():
    """20 s with mocap glitches (1 % of the samples) and slip bursts."""
    rng = np.random.default_rng(11)
    truth = shared_truth(NOMINAL, rng)
    sim = simulate_run(NOMINAL, truth, exciting(rng, duration_s=20.0), 20.0, rng,
                       SensorSettings(mocap=MocapSettings(outlier_prob=0.01)),
                       SlipSettings(slip_sigma=0.01, burst_rate_hz=0.1, burst_slip_sigma=0.05))
    return truth, sim.log


def test_registry_holds_every_estimator_name():
    # The Literal type the CLI offers and the registry calibrate dispatches on cannot drift.
    assert tuple(BACKENDS) == ESTIMATORS == ESTIMATOR_NAMES
    assert all(callable(solver) for solver in BACKENDS.values())


def test_unknown_names_and_bad_settings_are_input_errors(clean):
    _, log = clean
    with pytest.raises(InputError, match="unknown estimator 'nope'"):
        calibrate([log], NOMINAL, estimator="nope")  # type: ignore[arg-type]
    for bad in ({"loss": "l2"}, {"model": "per_axle"}, {"robust_k": 0.0},
                {"window_s": -0.5}, {"run_outlier_ratio": 0.5}):
        with pytest.raises(InputError):
            EstimationOptions(**bad)  # type: ignore[arg-type]
    for bad_solver in ({"max_iterations": 0}, {"damping_factor": 1.0},
                       {"initial_damping": 1e9}, {"start_step_factor": 0.5},
                       {"max_noise_updates": -1}, {"noise_significance": 0.0}):
        with pytest.raises(InputError):
            SolverParams(**bad_solver)  # type: ignore[arg-type]


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_iterations_are_counted_alike_and_the_limit_holds(clean, estimator):
    """An iteration is one trial step in every back end, so a limit of 2 means 2 steps."""
    _, log = clean
    free = calibrate([log], NOMINAL, EstimationOptions(), estimator)
    assert free.solution.status == "converged" and free.reliable
    assert 2 < free.solution.iterations <= SolverParams().max_iterations
    assert free.calibration.fit["iterations"] == free.solution.iterations
    capped = calibrate([log], NOMINAL, EstimationOptions(solver=SolverParams(max_iterations=2)),
                       estimator)
    sol = capped.solution
    assert (sol.status, sol.success, sol.iterations) == ("max-iterations", False, 2)
    assert not capped.reliable
    assert capped.messages[0].startswith("the estimator did not converge")


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_every_back_end_runs_the_cauchy_phase_and_beats_least_squares(glitchy, estimator):
    truth, log = glitchy
    huber = calibrate([log], NOMINAL, EstimationOptions(loss="huber"), estimator).solution
    cauchy = calibrate([log], NOMINAL, EstimationOptions(loss="cauchy"), estimator).solution
    plain = calibrate([log], NOMINAL, EstimationOptions(robust_k=np.inf), estimator).solution
    assert huber.success and cauchy.success and plain.success
    # The Cauchy tail is below Huber's for every outlier, so its optimum costs less: equal
    # costs would mean the loss option is ignored.
    assert huber.outlier_fraction > 0
    assert cauchy.cost < huber.cost
    # Plain least squares (robust_k = inf) works in every back end and sets nothing aside.
    assert plain.outlier_fraction == 0 and np.isfinite(plain.cost)

    def error(sol):
        return np.linalg.norm((sol.p - truth.params("shared")) * SCALE)

    assert error(cauchy) < 0.8 * error(plain), (error(cauchy), error(plain))


def test_plain_least_squares_is_the_same_objective_in_graph_and_lsq(clean):
    _, log = clean
    opts = EstimationOptions(robust_k=np.inf)
    g = calibrate([log], NOMINAL, opts, "graph").solution
    s = calibrate([log], NOMINAL, opts, "lsq").solution
    sd = np.sqrt(np.diag(g.covariance))
    assert np.all(np.abs(g.p - s.p) < 0.05 * sd), (g.p - s.p) / sd
    np.testing.assert_allclose(s.cost, g.cost, rtol=1e-6)
