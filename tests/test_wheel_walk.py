"""The additive wheel-angle random walk (issue 16): the simulator makes it, the noise model
predicts it (against Monte Carlo and finite differences), the variance components recover it
beside the slip, the filter and the files carry it, and files without it read as before.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from calib.errors import RobotFileError
from calib.estimate import EstimationOptions
from calib.estimate.noise import NoiseModel, describe_noise, increment_variances, window_covariance
from calib.estimate.problem import prepare_runs
from calib.estimate.residuals import body_increments, window_prediction
from calib.estimate.variance import estimate_noise
from calib.odometry import OdometryConfig, choose_noise
from calib.odometry.model import wheel_variance
from calib.robot import Calibration, NoiseRecord, Robot
from sim import kinematic as km
from sim import trajectories as tj
from sim.kinematic import SlipSettings
from sim.sensors import MocapSettings, SensorSettings, simulate_run
from sim.trajectories import exciting
from sim.truth import draw_truth
from sim.validation import load_scenario, shared_truth

NOMINAL = Robot.nominal_omr4()


@pytest.fixture(scope="module")
def truth() -> Robot:
    return draw_truth(NOMINAL, np.random.default_rng(7)).robot


@pytest.fixture(scope="module")
def excite() -> tj.Trajectory:
    return tj.exciting(np.random.default_rng(8), duration_s=20.0)


def test_simulated_walk_has_the_set_rate_whatever_the_motion(truth, excite):
    walk = 0.07
    clean = km.simulate_kinematic(truth, excite, 20.0, np.random.default_rng(1))
    walky = km.simulate_kinematic(truth, excite, 20.0, np.random.default_rng(1),
                                  km.SlipSettings(wheel_walk=walk))
    np.testing.assert_array_equal(clean.pose, walky.pose)  # the body moves as commanded
    err = walky.angle - clean.angle
    dt = 1e-3
    for lag in (1, 40, 400):
        d = err[lag:] - err[:-lag]
        # increments of a random walk: variance walk^2 * lag * dt, independent of the motion
        assert np.var(d) / (walk**2 * lag * dt) == pytest.approx(1.0, abs=0.15 if lag < 400
                                                                  else 0.35)
    # the first three random streams are those of a run without the walk
    slip = km.SlipSettings(slip_sigma=0.02)
    a = km.simulate_kinematic(truth, excite, 3.0, np.random.default_rng(3), slip)
    b = km.simulate_kinematic(truth, excite, 3.0, np.random.default_rng(3),
                              km.SlipSettings(slip_sigma=0.02, wheel_walk=1e-300))
    np.testing.assert_allclose(a.angle, b.angle, atol=1e-12)


def test_reference_loop_and_chunks_agree_with_the_walk(truth, excite):
    slip = km.SlipSettings(slip_sigma=0.02, wheel_walk=0.05, ripple_frac=0.01)
    vec = km.simulate_kinematic(truth, excite, 3.0, np.random.default_rng(4), slip,
                                chunk_steps=701)
    ref = km.simulate_kinematic_reference(truth, excite, 3.0, np.random.default_rng(4), slip)
    np.testing.assert_allclose(vec.angle, ref.angle, atol=1e-11)
    other = km.simulate_kinematic(truth, excite, 3.0, np.random.default_rng(4), slip,
                                  chunk_steps=250)
    np.testing.assert_allclose(vec.angle, other.angle, atol=1e-11)


def test_increment_variance_adds_walk_squared_dt():
    phi = np.array([[0.0, 0.1, -0.5], [1.0, 0.0, 0.2]])
    dt = np.array([0.04, 0.01])
    base = NoiseModel(slip_sigma=0.3)
    walky = NoiseModel(slip_sigma=0.3, wheel_walk=0.06)
    diff = increment_variances(phi, dt, 28000.0, walky) - increment_variances(phi, dt, 28000.0,
                                                                              base)
    np.testing.assert_allclose(diff, 0.06**2 * dt[:, None] * np.ones((1, 3)), rtol=1e-12)
    # the filter's wheel noise has the same two terms (without the quantisation it carries)
    np.testing.assert_allclose(
        wheel_variance(phi, dt, 0.3, 1e-3, 0.06),
        0.3**2 * phi**2 * np.minimum(1e-3 / dt, 1.0)[:, None] + 0.06**2 * dt[:, None])


def test_window_covariance_of_the_walk_matches_monte_carlo():
    """The walk's increments through the arc Jacobian: the predicted window pose's covariance
    against the spread of windows composed from walk-perturbed increments."""
    rng = np.random.default_rng(5)
    model = NOMINAL.params("shared")
    from calib.kinematics import ParamModel
    pm = ParamModel.shared(3)
    n_inc = 40
    phi = rng.normal(0.0, 0.3, (n_inc, 3)) + np.array([0.2, -0.1, 0.3])
    dt = np.full(n_inc, 0.01)
    win = np.zeros(n_inc, dtype=np.int64)
    xi, dxi, fmat = body_increments(pm, model, NOMINAL.beta, phi)
    d, _, jj = window_prediction(xi, dxi, win, 1)
    walk = 0.08
    var = walk**2 * dt[:, None] * np.ones((1, 3))
    cov = window_covariance(jj, fmat, var, win, 1)[0]
    draws = []
    for _ in range(4000):
        noisy = phi + walk * np.sqrt(dt)[:, None] * rng.standard_normal(phi.shape)
        x2, dx2, _ = body_increments(pm, model, NOMINAL.beta, noisy)
        draws.append(window_prediction(x2, dx2, win, 1)[0][0] - d[0])
    emp = np.cov(np.array(draws).T)
    np.testing.assert_allclose(np.diag(emp), np.diag(cov), rtol=0.1)
    # the window's Jacobian with respect to the increments: central differences
    h = 1e-6
    k, j = 7, 1
    up, dn = phi.copy(), phi.copy()
    up[k, j] += h
    dn[k, j] -= h
    xu, du, _ = body_increments(pm, model, NOMINAL.beta, up)
    xd, dd, _ = body_increments(pm, model, NOMINAL.beta, dn)
    fd = (window_prediction(xu, du, win, 1)[0][0] - window_prediction(xd, dd, win, 1)[0][0]) / (
        2 * h)
    np.testing.assert_allclose((jj[k] @ fmat)[:, j], fd, rtol=1e-5, atol=1e-9)


@pytest.mark.slow
def test_variance_components_recover_planted_slip_and_walk():
    rng = np.random.default_rng(21)
    truth = shared_truth(NOMINAL, rng)
    sensors = SensorSettings(mocap=MocapSettings(rate_hz=25.0, sigma_pos_m=0.3e-3,
                                                 sigma_yaw_deg=0.2))
    slip, walk = 0.3, 0.066
    logs = []
    for k in range(3):
        motion = exciting(rng, duration_s=60.0, max_speed_mps=1.0, max_yaw_rate_radps=3.0,
                          max_accel_mps2=3.0)
        logs.append(simulate_run(NOMINAL, truth, motion, 60.0, rng, sensors,
                                 SlipSettings(slip_sigma=slip, wheel_walk=walk),
                                 name=f"sim{k}").log)
    runs, layout = prepare_runs(logs, truth, EstimationOptions())
    est = estimate_noise(runs, layout, truth.params("shared"), NOMINAL.beta, NoiseModel(),
                         max_iterations=60, tol=1e-3)
    assert est.converged
    n = est.noise
    assert n.wheel_walk / walk == pytest.approx(1.0, abs=0.15)
    assert n.slip_sigma / slip == pytest.approx(1.0, abs=0.3)
    assert n.sigma_pos_m / 0.3e-3 == pytest.approx(1.0, abs=0.1)
    assert n.sigma_yaw_deg / 0.2 == pytest.approx(1.0, abs=0.1)
    for c in est.chi2:
        assert est.chi2[c] == pytest.approx(est.redundancy[c], rel=0.03)


@pytest.mark.xfail(strict=True, reason=(
    "on a 30 s log of a slip-only robot the variance components give the walk 21 % of the "
    "wheel redundancy (walk and slip trade on short logs); open in issue 16"))
def test_a_walk_free_robot_gets_no_walk():
    rng = np.random.default_rng(3)
    truth = shared_truth(NOMINAL, rng)
    motion = exciting(rng, duration_s=30.0, max_speed_mps=1.0, max_yaw_rate_radps=3.0,
                      max_accel_mps2=3.0)
    log = simulate_run(NOMINAL, truth, motion, 30.0, rng, SensorSettings(),
                       SlipSettings(slip_sigma=0.02)).log
    runs, layout = prepare_runs([log], truth, EstimationOptions())
    est = estimate_noise(runs, layout, truth.params("shared"), NOMINAL.beta, NoiseModel(),
                         max_iterations=40)
    assert est.converged
    # no walk, or one holding a negligible share of the wheels' variance (the real wheels':
    # 0.05-0.075 rad/sqrt(s))
    assert est.noise.wheel_walk < 2e-3
    assert est.redundancy["wheel_walk"] < 0.03 * est.redundancy["slip"]
    assert est.noise.slip_sigma / 0.02 == pytest.approx(1.0, abs=0.25)


def test_a_noise_section_without_the_walk_reads_as_before(tmp_path):
    cal = Calibration(NOMINAL, noise=NoiseRecord(0.5, 0.3, 0.2, True))
    path = tmp_path / "old.yaml"
    cal.write(path)
    doc = yaml.safe_load(path.read_text())
    assert "wheel_walk" not in doc["noise"]  # as files written before the walk
    back = Calibration.from_yaml(path)
    assert back.noise == NoiseRecord(0.5, 0.3, 0.2, True)
    assert back.noise.wheel_walk is None
    choice = choose_noise(back, None, str(path))
    assert (choice.slip_sigma, choice.wheel_walk, choice.source) == (0.5, 0.0, "calibration")
    # with the walk: written, read back and handed to the filter
    new = Calibration(NOMINAL, noise=NoiseRecord(0.5, 0.3, 0.2, True, 0.066))
    new.write(tmp_path / "new.yaml")
    back = Calibration.from_yaml(tmp_path / "new.yaml")
    assert back.noise.wheel_walk == pytest.approx(0.066)
    choice = choose_noise(back, None, "new")
    cfg = OdometryConfig.from_calibration(back, slip_sigma=choice.slip_sigma,
                                          wheel_walk=choice.wheel_walk)
    assert cfg.wheel_walk == pytest.approx(0.066)
    # a flag replaces one level and keeps the other
    assert choose_noise(back, 0.1, "new").wheel_walk == pytest.approx(0.066)
    assert choose_noise(back, None, "new", 0.0).wheel_walk == 0.0


def test_noise_walk_out_of_range_is_refused(tmp_path):
    path = tmp_path / "bad.yaml"
    Calibration(NOMINAL, noise=NoiseRecord(0.5, 0.3, 0.2, True, 0.066)).write(path)
    text = path.read_text().replace("wheel_walk: 0.066", "wheel_walk: -1")
    path.write_text(text)
    with pytest.raises(RobotFileError, match=r"noise\.wheel_walk"):
        Calibration.from_yaml(path)


def test_describe_noise_names_both_wheel_terms_with_units():
    line = describe_noise(NoiseModel(0.3e-3, 0.2, 0.66, wheel_walk=0.05))
    assert "wheel slip 0.66 per 1 ms step" in line
    assert "wheel walk 0.05 rad/sqrt(s)" in line
    assert "mocap 0.3 mm / 0.2 deg" in line


def test_the_real_like_scenario_estimates_the_noise():
    sc = load_scenario("real-like")
    assert sc.estimate_noise and sc.wheel_walk == pytest.approx(0.05)
    assert sc.noise_model().wheel_walk == pytest.approx(0.05)
    assert sc.noise_model().stamp_jitter_s == pytest.approx(2.5e-3)


# ---------------------------------------------------------------- the stamp jitter
def _jitter_logs(jitter_s: float, seed: int = 21, n_runs: int = 3, duration_s: float = 60.0):
    from sim.sensors import EncoderSettings
    rng = np.random.default_rng(seed)
    truth = shared_truth(NOMINAL, rng)
    sensors = SensorSettings(encoder=EncoderSettings(rate_hz=25.0, jitter_s=jitter_s),
                             mocap=MocapSettings(rate_hz=25.0, sigma_pos_m=0.3e-3,
                                                 sigma_yaw_deg=0.2))
    logs = []
    for k in range(n_runs):
        motion = exciting(rng, duration_s=duration_s, max_speed_mps=1.0, max_yaw_rate_radps=3.0,
                          max_accel_mps2=3.0)
        logs.append(simulate_run(NOMINAL, truth, motion, duration_s, rng, sensors,
                                 SlipSettings(slip_sigma=0.3, wheel_walk=0.066),
                                 name=f"sim{k}").log)
    return truth, logs


def test_stamp_basis_is_the_pose_offset_of_a_late_wheel_reading():
    """Reading wheel i d seconds late moves its angle by omega_i d; through the nominal forward
    matrix and the heading that is the pose offset the basis predicts."""
    truth, logs = _jitter_logs(0.0, n_runs=1, duration_s=10.0)
    run = prepare_runs(logs, truth, EstimationOptions())[0][0]
    basis = run.stamp_basis
    assert basis.shape == (run.n_poses, 3, 3)
    k, i, d = 120, 1, 1e-4
    rate = np.gradient(run.enc_phi[:, i], run.enc_t)
    dphi = np.zeros(3)
    dphi[i] = np.interp(run.gt_t[k], run.enc_t, rate) * d
    body = run.nominal_forward @ dphi
    c, s = np.cos(run.gt_pose[k, 2]), np.sin(run.gt_pose[k, 2])
    world = np.array([c * body[0] - s * body[1], s * body[0] + c * body[1], body[2]])
    np.testing.assert_allclose(basis[k][:, i] * d, world, rtol=1e-12, atol=1e-15)
    noise = NoiseModel(0.3e-3, 0.2, 0.3, stamp_jitter_s=2e-3)
    cov = noise.prior_covariance(basis)
    np.testing.assert_allclose(cov[k] - np.diag(noise.mocap_sigmas() ** 2),
                               4e-6 * basis[k] @ basis[k].T, rtol=1e-12, atol=1e-18)


def test_simulated_encoder_jitter_has_the_set_level():
    from sim.sensors import EncoderSettings
    rng = np.random.default_rng(2)
    truth = shared_truth(NOMINAL, rng)
    motion = exciting(np.random.default_rng(3), duration_s=20.0, max_speed_mps=1.0)
    runs = {}
    for jit in (0.0, 3e-3):
        s = SensorSettings(encoder=EncoderSettings(rate_hz=25.0, jitter_s=jit,
                                                   random_phase=False))
        runs[jit] = simulate_run(NOMINAL, truth, motion, 20.0, np.random.default_rng(4), s,
                                 name="j").log
    d = (runs[3e-3].ticks - runs[0.0].ticks) * (2 * np.pi / truth.ticks_per_rev)
    rate = np.gradient(runs[0.0].ticks * (2 * np.pi / truth.ticks_per_rev), runs[0.0].enc_t,
                       axis=0)
    fast = np.abs(rate) > 2.0
    z = d[fast] / (rate[fast] * 3e-3)
    assert np.std(z) == pytest.approx(1.0, abs=0.15)  # ticks quantise the small shifts a bit


@pytest.mark.slow
def test_variance_components_recover_a_planted_stamp_jitter():
    truth, logs = _jitter_logs(4e-3)
    runs, layout = prepare_runs(logs, truth, EstimationOptions())
    est = estimate_noise(runs, layout, truth.params("shared"), NOMINAL.beta, NoiseModel(),
                         max_iterations=80, tol=1e-3, jitter=True)
    assert est.converged
    n = est.noise
    assert n.stamp_jitter_s / 4e-3 == pytest.approx(1.0, abs=0.15)
    assert n.wheel_walk / 0.066 == pytest.approx(1.0, abs=0.15)
    assert n.slip_sigma / 0.3 == pytest.approx(1.0, abs=0.3)
    assert n.sigma_pos_m / 0.3e-3 == pytest.approx(1.0, abs=0.15)


def test_the_export_counts_the_walk_in_its_covariances():
    from calib.export import ExportOptions, export
    cal = Calibration(NOMINAL)
    plain = export(cal, "omni-wheel-drive-controller", [], ExportOptions(slip=0.01))
    walky = export(cal, "omni-wheel-drive-controller", [],
                   ExportOptions(slip=0.01, wheel_walk=0.05))
    for kind in ("pose", "twist"):
        a = np.asarray(plain.covariance_parts[kind]["slip"])
        b = np.asarray(walky.covariance_parts[kind]["slip"])
        assert np.all(b > a), (kind, a, b)
