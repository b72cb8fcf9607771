"""Estimators: one suite over every back end; recover planted parameters; Jacobians; bad input.

Synthetic runs are short (30 s) so the suite stays fast; the accuracy figures of the issue are
measured by ``benchmarks/bench_calibration.py``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from numdiff import numdiff

from calib.errors import EstimateUnreliable, EstimationError
from calib.estimate import ESTIMATORS, EstimationOptions, calibrate, cramer_rao_bound
from calib.estimate.consistency import cluster_inflation, cluster_threshold, run_scales
from calib.estimate.problem import prepare_runs
from calib.estimate.residuals import base_poses, odometry_terms
from calib.estimate.robust import robust_cost, robust_weights, scipy_loss
from calib.robot import Robot
from sim.kinematic import SlipSettings
from sim.sensors import SensorSettings, simulate_run
from sim.trajectories import exciting, line, rotation
from sim.validation import shared_truth as _shared_truth

NOMINAL = Robot.nominal_omr4()


def shared_truth(rng: np.random.Generator) -> Robot:
    return _shared_truth(NOMINAL, rng)


@pytest.fixture(scope="module")
def scenario():
    rng = np.random.default_rng(7)
    truth = shared_truth(rng)
    res = simulate_run(NOMINAL, truth, exciting(rng, duration_s=30.0), 30.0, rng,
                       SensorSettings(), SlipSettings(slip_sigma=0.01))
    return truth, res


#: How far each back end may be from the truth on the 30 s scenario: skew in deg, r and L
#: relative. The factor-graph objective (graph, lsq) has a skew std of about 0.006 deg there,
#: windowed about 0.08 deg; an absolute bound also catches a std inflated to hide an error.
TOLERANCE = {"graph": (0.03, 1e-3, 1e-3), "lsq": (0.03, 1e-3, 1e-3),
             "windowed": (0.2, 3e-3, 5e-3)}


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_recovers_planted_parameters_within_predicted_std(scenario, estimator):
    truth, res = scenario
    result = calibrate([res.log], NOMINAL, EstimationOptions(), estimator)
    assert result.reliable, result.messages
    p, cov = result.solution.p, result.solution.covariance
    err = (p - truth.params("shared")) / np.sqrt(np.diag(cov))
    assert np.all(np.abs(err) < 5.0), err
    # The noise model matches the simulation, so the residuals are consistent.
    assert 0.8 < result.solution.variance_factor < 1.3
    cal = result.calibration
    assert cal.model == "shared" and cal.fit["estimator"] == estimator
    tol_skew, tol_r, tol_arm = TOLERANCE[estimator]
    skew_err = [c.skew_deg - t.skew_deg for c, t in zip(cal.robot.wheels, truth.wheels,
                                                        strict=True)]
    assert np.all(np.abs(skew_err) < tol_skew), skew_err
    assert abs(cal.robot.radius[0] / truth.radius[0] - 1) < tol_r
    assert abs(cal.robot.arm[0] / truth.arm[0] - 1) < tol_arm


def test_backends_agree_and_match_the_cramer_rao_bound(scenario):
    truth, res = scenario
    g = calibrate([res.log], NOMINAL, EstimationOptions(), "graph")
    s = calibrate([res.log], NOMINAL, EstimationOptions(), "lsq")
    sd = np.sqrt(np.diag(g.solution.covariance))
    assert np.all(np.abs(g.solution.p - s.solution.p) < 0.2 * sd)
    crb, names = cramer_rao_bound([res.log], truth, EstimationOptions(), [res.truth_pose])
    assert names[:5] == ("skew_1", "skew_2", "skew_3", "radius", "arm")
    ratio = sd / np.sqrt(np.diag(crb))
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio


def test_initialiser_from_far_off_nominal(scenario):
    # Nominal skews of 5 deg and radii 5 % off: the linear initialiser needs no good guess.
    _, res = scenario
    bad = NOMINAL.with_params("shared", [np.radians(5), np.radians(-5), np.radians(5),
                                         0.042, 0.19])
    result = calibrate([res.log], bad, EstimationOptions(), "graph")
    good = calibrate([res.log], NOMINAL, EstimationOptions(), "graph")
    assert result.reliable
    # Same optimum whatever the start: the nominal values only name wheels and signs.
    sd = np.sqrt(np.diag(good.solution.covariance))
    assert np.all(np.abs(result.solution.p - good.solution.p) < 1e-3 * sd)


def test_odometry_jacobians_against_central_differences(scenario):
    truth, res = scenario
    opts = EstimationOptions(marker_offset=True, clock_offset=True)
    log = replace(res.log, gt_t=res.log.gt_t[:80], gt_pose=res.log.gt_pose[:80])
    runs, layout = prepare_runs([log], NOMINAL, replace(opts, clock_offset=False))
    layout = replace(layout, clock_runs=1)
    run = runs[0]
    p = np.r_[truth.params("shared"), 0.01, -0.02, 0.003]
    poses, _ = base_poses(run, layout, p)
    beta = NOMINAL.beta
    t = odometry_terms(run, 0, layout, p, poses, beta, opts.noise)

    def e_of_p(q):
        return odometry_terms(run, 0, layout, q, poses, beta, opts.noise).e.ravel()

    num = numdiff(e_of_p, p, 1e-7).reshape(t.e.shape[0], 3, p.size)
    np.testing.assert_allclose(t.jp, num, rtol=1e-4, atol=1e-7)

    def e_of_x(x, window):
        q = poses.copy()
        q[5] = x
        return odometry_terms(run, 0, layout, p, q, beta, opts.noise).e[window]

    np.testing.assert_allclose(t.ja[5], numdiff(lambda x: e_of_x(x, 5), poses[5], 1e-7),
                               atol=1e-7)
    np.testing.assert_allclose(t.jb[4], numdiff(lambda x: e_of_x(x, 4), poses[5], 1e-7),
                               atol=1e-7)


def _degenerate(traj, seconds):
    rng = np.random.default_rng(3)
    res = simulate_run(NOMINAL, shared_truth(rng), traj, seconds, rng, SensorSettings())
    return res.log


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_straight_line_is_not_identifiable(estimator):
    log = _degenerate(line(length_m=3.0, speed_mps=0.3), 12.0)
    with pytest.raises(EstimateUnreliable, match="too little rotation to separate L"):
        calibrate([log], NOMINAL, estimator=estimator)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_pure_rotation_is_not_identifiable(estimator):
    log = _degenerate(rotation(turns=2.0, yaw_rate_radps=1.0), 14.0)
    with pytest.raises(EstimateUnreliable, match="pure rotation"):
        calibrate([log], NOMINAL, estimator=estimator)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_no_overlap_is_an_input_error_and_too_short_unreliable(scenario, estimator):
    _, res = scenario
    shifted = replace(res.log, gt_t=res.log.gt_t + 1000.0)
    with pytest.raises(EstimationError, match="do not overlap"):
        calibrate([shifted], NOMINAL, estimator=estimator)
    short = replace(res.log, gt_t=res.log.gt_t[:5], gt_pose=res.log.gt_pose[:5])
    with pytest.raises(EstimateUnreliable, match="too short to calibrate on"):
        calibrate([short], NOMINAL, estimator=estimator)
    with pytest.raises(EstimationError, match="no runs"):
        calibrate([], NOMINAL, estimator=estimator)
    blind = replace(res.log, gt_t=np.zeros(0), gt_pose=np.zeros((0, 3)))
    with pytest.raises(EstimationError, match="no ground-truth poses"):
        calibrate([blind], NOMINAL, estimator=estimator)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_flipped_encoder_sign_is_named(scenario, estimator):
    _, res = scenario
    wheels = list(NOMINAL.wheels)
    wheels[1] = replace(wheels[1], encoder_sign=-1)
    with pytest.raises(EstimationError, match="wheel 2"):
        calibrate([res.log], replace(NOMINAL, wheels=tuple(wheels)), estimator=estimator)


def test_runs_are_checked_against_robot(scenario):
    _, res = scenario
    four = replace(res.log, wheel_names=(*res.log.wheel_names, "extra"),
                   ticks=np.hstack([res.log.ticks, res.log.ticks[:, :1]]))
    with pytest.raises(EstimationError, match="has 4 wheels, the robot 3"):
        calibrate([four], NOMINAL)


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_loss_weights_are_its_derivative(loss):
    k = 3.0
    s = np.array([0.1, 1.0, 2.9, 3.1, 5.0, 40.0])
    h = 1e-6
    drho = np.array([(robust_cost(np.array([v + h]), k, loss)
                      - robust_cost(np.array([v - h]), k, loss)) / (2 * h) for v in s])
    np.testing.assert_allclose(robust_weights(s, k, loss), drho / s, rtol=1e-6)
    np.testing.assert_allclose(robust_weights(s, np.inf, loss), 1.0)
    if loss == "cauchy":
        z = (s / k) ** 2
        rho = scipy_loss(loss)(z)
        # scipy's cost is f_scale^2 / 2 * rho(z): ours exactly.
        np.testing.assert_allclose(0.5 * k * k * rho[0],
                                   [robust_cost(np.array([v]), k, loss) for v in s])
        num1 = (scipy_loss(loss)(z + 1e-7)[0] - scipy_loss(loss)(z - 1e-7)[0]) / 2e-7
        np.testing.assert_allclose(rho[1], num1, rtol=1e-5)
        num2 = (scipy_loss(loss)(z + 1e-6)[1] - scipy_loss(loss)(z - 1e-6)[1]) / 2e-6
        np.testing.assert_allclose(rho[2][z != 1], num2[z != 1], rtol=1e-4, atol=1e-9)


def test_cluster_inflation_finds_runs_that_disagree(rng):
    # Scores drawn as the noise model says (cov(g_r) = I_r): no inflation with many runs.
    p, runs = 3, 400
    base = np.diag([4.0, 1.0, 9.0])
    infos = np.broadcast_to(base, (runs, p, p)).copy()
    chol = np.linalg.cholesky(base)
    scores = rng.normal(size=(runs, p)) @ chol.T
    scores -= scores.mean(axis=0)  # at the optimum the scores sum to zero
    cov = np.linalg.inv(infos.sum(axis=0))
    assert np.all(cluster_inflation(infos, scores, cov) < 1.15)
    # Runs three times as scattered as the model says: the std grows about threefold.
    inflated = cluster_inflation(infos, 3.0 * scores, cov)
    assert np.all((inflated > 2.6) & (inflated < 3.4)), inflated


def test_cluster_inflation_leaves_honest_low_dof_runs_alone(rng):
    # Eight runs as scattered as the model says (pose fixes: few dof per run). Their variance
    # ratio is about chi2_7 / 7, above 1 half of the time: the test at 0.99 inflates about 1 %
    # of the parameters, max(1, ratio) alone about half of them (by 10-40 %).
    p, runs, trials = 5, 8, 400
    base = np.diag([4.0, 1.0, 9.0, 2.0, 0.5])
    infos = np.broadcast_to(base, (runs, p, p)).copy()
    chol = np.linalg.cholesky(base)
    cov = np.linalg.inv(infos.sum(axis=0))
    inflated = []
    for _ in range(trials):
        scores = rng.normal(size=(runs, p)) @ chol.T
        scores -= scores.mean(axis=0)
        inflated.append(cluster_inflation(infos, scores, cov) > 1.0)
    share = float(np.mean(inflated))
    assert share < 0.03, share
    assert cluster_threshold(8) == pytest.approx(18.475 / 7, rel=1e-3)


def test_run_to_run_check_agrees_across_back_ends(rng):
    # Eight honest runs: GTSAM's elimination and scipy.sparse give the same per-run scores, so
    # the same inflation; and honest data are not inflated by much.
    truth = shared_truth(rng)
    logs = [simulate_run(NOMINAL, truth, exciting(rng, duration_s=15.0), 15.0, rng,
                         SensorSettings(), SlipSettings(slip_sigma=0.01), name=f"r{k}").log
            for k in range(8)]
    g = calibrate(logs, NOMINAL, EstimationOptions(), "graph").solution
    s = calibrate(logs, NOMINAL, EstimationOptions(), "lsq").solution
    np.testing.assert_allclose(g.extra["std_inflation"], s.extra["std_inflation"], rtol=0.05)
    assert np.all(g.extra["std_inflation"] < 2.0)


def test_a_singular_bound_is_named():
    """A pure rotation cannot tell r from L: the bound says so on one line, naming the
    variable, not with GTSAM's bare RuntimeError."""
    rng = np.random.default_rng(1)
    truth = shared_truth(rng)
    res = simulate_run(NOMINAL, truth, rotation(), 10.0, rng, SensorSettings(),
                       SlipSettings(slip_sigma=0.0))
    with pytest.raises(EstimateUnreliable, match="the Cramer-Rao bound does not exist") as info:
        cramer_rao_bound([res.log], truth, EstimationOptions())
    msg = str(info.value)
    assert "\n" not in msg and "Indeterminate linear system detected" in msg
    assert "Thrown when" not in msg


def test_run_check_tells_a_bad_run_from_chance():
    """Eight runs of 3 degrees of freedom each (start and end fixes): chance alone seldom
    makes one look odd, while a run with ten times the noise variance is found; for mocap runs
    (thousands of dof) the ratio to the median decides, as before."""
    rng = np.random.default_rng(11)
    dof = np.full(8, 3.0)
    chance = [np.any(run_scales(rng.chisquare(3, 8) / 3, 4.0, dof) > 1) for _ in range(1000)]
    plain = [np.any(run_scales(rng.chisquare(3, 8) / 3, 4.0) > 1) for _ in range(1000)]
    assert np.mean(chance) < 0.02 < 0.1 < np.mean(plain)
    found = [run_scales(np.r_[10 * rng.chisquare(3), rng.chisquare(3, 7)] / 3, 4.0,
                        dof)[0] > 1 for _ in range(1000)]
    assert np.mean(found) > 0.4
    big = np.full(8, 3000.0)
    mocap = np.r_[5.0, np.ones(7)] * rng.chisquare(3000, 8) / 3000
    np.testing.assert_array_equal(run_scales(mocap, 4.0, big) > 1, run_scales(mocap, 4.0) > 1)
    assert run_scales(mocap, 4.0, big)[0] > 4.0


def test_auto_turns_to_windowed_when_the_graph_is_singular(scenario):
    """Per-wheel arms with a marker offset are one gauge: the graph back end finds its system
    singular (exit 1 when asked for by name); ``auto`` turns to windowed, whose analysis names
    the gauge and marks the calibration unreliable."""
    _, res = scenario
    opts = EstimationOptions(model="per-wheel", marker_offset=True)
    with pytest.raises(EstimateUnreliable, match="singular at the estimate"):
        calibrate([res.log], NOMINAL, opts, "graph")
    lines: list[str] = []
    out = calibrate([res.log], NOMINAL, opts, "auto", log=lines.append)
    sel = out.calibration.fit["estimator_selection"]
    assert sel["chosen"] == "windowed" and sel["why"].startswith("the graph back end failed")
    assert any(line.startswith("estimator: windowed (the graph back end failed") for line in lines)
    assert not out.reliable
    assert any("marker offset and the arms form one gauge" in w
               for w in out.calibration.fit["weak_directions"])
