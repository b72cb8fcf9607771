"""The filterpy filter: each of filterpy's pitfalls shown on the raw class and handled on ours,
the frozen validated configuration and its factory, and the Schmidt consider treatment."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from calib import se2
from calib.errors import InputError
from calib.odometry import model
from calib.odometry.ekf import GyroNoise, OdometryConfig, OdometryEKF, make_filter
from calib.robot import Calibration, Robot

ROBOT = Robot.nominal_omr4().with_params("shared", [0.01, -0.02, 0.015, 0.0402, 0.199])


def _turning_filter(gyro: bool = False, **kw) -> OdometryEKF:
    f = make_filter(OdometryConfig.for_robot(ROBOT, gyro=GyroNoise() if gyro else None, **kw),
                    start_pose=(0.5, -0.3, 0.2))
    x = f.x.copy()
    x[model.TWIST, 0] = (0.4, 0.1, 2.5)  # a sharp turn
    f.x = x
    return f


# --------------------------------------------------------------------------- predict
def test_filterpy_predict_is_linear_ours_integrates_the_arc_with_the_jacobian():
    ours = _turning_filter()
    s0 = ours.state.copy()
    dt = 0.1
    ours.predict(dt)
    exact = se2.compose(s0[model.POSE], se2.exp(s0[model.TWIST] * dt))
    np.testing.assert_allclose(ours.pose, exact, atol=1e-15)
    # F is the analytic Jacobian at the prior state, which x = F x does not reproduce
    _, f_expect, _ = model.predict_model(s0[: ours.config.n_est], dt, ours.config.layout,
                                         ours.config.accel_var, 0.0, ours.config.quant_var)
    np.testing.assert_allclose(ours.F, f_expect)
    raw = ExtendedKalmanFilter(dim_x=ours.dim_x, dim_z=3)
    raw.x = s0[:, None].copy()
    raw.F = ours.F.copy()
    raw.predict()
    assert np.linalg.norm(raw.x[:2, 0] - exact[:2]) > 1e-2  # filterpy's linear step is off
    # the covariance is F P F^T + Q with our F and Q
    assert np.all(np.linalg.eigvalsh(ours.P) > -1e-15)


def test_predict_update_is_refused():
    f = _turning_filter()
    with pytest.raises(NotImplementedError, match="predict_update"):
        f.predict_update(np.zeros(3), lambda x: np.zeros((3, f.dim_x)), lambda x: np.zeros(3))


# --------------------------------------------------------------------------- update
def _crossing_update(f: ExtendedKalmanFilter, z: np.ndarray) -> None:
    """An update whose correction pushes theta over +pi through its correlation with omega."""
    d = f.dim_x
    x = f.x.copy()
    x[2, 0] = np.pi - 1e-3
    x[5, 0] = 0.0
    f.x = x
    p = np.eye(d) * 1e-6
    p[2, 2], p[5, 5], p[2, 5] = 1e-2, 1.0, 0.099  # heading strongly tied to omega
    p[5, 2] = p[2, 5]
    f.P = p
    h = np.zeros((1, d))
    h[0, 5] = 1.0
    f.update(z, lambda x: h, lambda x: h @ x, R=np.array([[1e-4]]))


def test_filterpy_leaves_theta_beyond_pi_ours_wraps_it():
    ours = _turning_filter()
    raw = ExtendedKalmanFilter(dim_x=ours.dim_x, dim_z=1)
    _crossing_update(raw, np.array([[1.0]]))
    assert raw.x[2, 0] > np.pi
    _crossing_update(ours, np.array([[1.0]]))
    assert -np.pi <= ours.x[2, 0] < np.pi
    assert ours.x[2, 0] == pytest.approx(se2.wrap_angle(raw.x[2, 0]))
    assert ours.x_post[2, 0] == ours.x[2, 0]


def test_filterpy_broadcasts_a_1d_z_ours_takes_it_as_a_column():
    ours = _turning_filter()
    d = ours.dim_x
    h = np.zeros((3, d))
    h[:, 3:6] = np.eye(3)
    z = np.array([0.41, 0.09, 2.49])
    raw = ExtendedKalmanFilter(dim_x=d, dim_z=3)
    raw.x, raw.P = ours.x.copy(), ours.P.copy()
    raw.update(z, lambda x: h, lambda x: h @ x, R=np.eye(3) * 1e-4)
    assert raw.x.shape == (d, 3)  # x silently became a matrix
    column = _turning_filter()
    column.update(z[:, None], lambda x: h, lambda x: h @ x, R=np.eye(3) * 1e-4)
    ours.update(z, lambda x: h, lambda x: h @ x, R=np.eye(3) * 1e-4)
    assert ours.x.shape == (d, 1)
    np.testing.assert_array_equal(ours.x, column.x)
    with pytest.raises(InputError, match="shape"):
        ours.update(np.zeros(4), lambda x: h, lambda x: h @ x, R=np.eye(3))
    with pytest.raises(InputError, match="shape"):
        ours.update(np.zeros((3, 2)), lambda x: h, lambda x: h @ x, R=np.eye(3))
    with pytest.raises(InputError, match="h\\(x\\)"):
        ours.update(z, lambda x: h, lambda x: np.zeros(2), R=np.eye(3))


def test_update_is_filterpys_joseph_form():
    ours = _turning_filter()
    d = ours.dim_x
    h = np.zeros((3, d))
    h[:, 3:6] = np.eye(3)
    r = np.eye(3) * 1e-4
    raw = ExtendedKalmanFilter(dim_x=d, dim_z=3)
    raw.x, raw.P = ours.x.copy(), ours.P.copy()
    z = np.array([[0.41], [0.09], [2.49]])
    raw.update(z, lambda x: h, lambda x: h @ x, R=r)
    ours.update(z, lambda x: h, lambda x: h @ x, R=r)
    np.testing.assert_allclose(ours.x, raw.x, atol=1e-15)
    np.testing.assert_allclose(ours.P, 0.5 * (raw.P + raw.P.T), atol=1e-18)


# --------------------------------------------------------------------------- configuration
def test_the_configuration_is_frozen_and_the_filter_is_not_configured_by_attributes():
    cfg = OdometryConfig.for_robot(ROBOT)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.slip_sigma = 0.5  # type: ignore[misc]
    f = make_filter(cfg)
    for name in ("Q", "R", "F", "B", "dim_x", "config"):
        with pytest.raises(AttributeError, match="make_filter"):
            setattr(f, name, np.eye(3))
    with pytest.raises(InputError):
        OdometryEKF("not a config")  # type: ignore[arg-type]


@pytest.mark.parametrize("field, value, match", [
    ("slip_sigma", -0.01, "slip_sigma"),
    ("slip_tau_s", 0.0, "slip_tau_s"),
    ("accel_sigma", (0.5, 0.0, 1.0), "accel_sigma"),
    ("accel_sigma", (0.5, 1.0), "3 entries"),
    ("accel_sigma", (0.5, np.nan, 1.0), "finite"),
    ("initial_twist_sigma", (1.0, 1.0, -1.0), "initial_twist_sigma"),
    ("gate_prob", 1.0, "gate_prob"),
    ("max_interval_s", -1.0, "max_interval_s"),
    ("model", "general", "model"),
    ("gate", "yes", "gate"),
])
def test_bad_configuration_values_are_refused(field, value, match):
    with pytest.raises(InputError, match=match):
        OdometryConfig(ROBOT, **{field: value})


def test_bad_parameter_covariances_are_refused():
    with pytest.raises(InputError, match="shape"):
        OdometryConfig(ROBOT, "shared", np.eye(9))
    with pytest.raises(InputError, match="finite"):
        OdometryConfig(ROBOT, "shared", np.full((5, 5), np.nan))
    with pytest.raises(InputError, match="symmetric"):
        OdometryConfig(ROBOT, "shared", np.triu(np.ones((5, 5))))
    bad = np.eye(5)
    bad[0, 0] = -1.0
    with pytest.raises(InputError, match="positive semi-definite"):
        OdometryConfig(ROBOT, "shared", bad)
    with pytest.raises(InputError, match="GyroNoise"):
        GyroNoise(sigma_radps=0.0)
    cfg = OdometryConfig(ROBOT, "shared", np.eye(5) * 1e-8)
    assert cfg.param_cov is not None and not cfg.param_cov.flags.writeable


def test_from_calibration_takes_the_model_block_in_radians():
    names = ("skew_1", "skew_2", "skew_3", "radius", "arm", "marker_x", "marker_y")
    std = np.array([0.05, 0.04, 0.03, 1e-5, 2e-5, 1e-3, 1e-3])  # skews in deg
    cov = np.diag(std**2)
    cov[0, 3] = cov[3, 0] = 0.5 * std[0] * std[3]
    cal = Calibration(ROBOT, "shared", None, names, cov)
    cfg = OdometryConfig.from_calibration(cal, gyro=GyroNoise())
    assert cfg.model == "shared" and cfg.gyro is not None
    assert cfg.param_cov is not None
    np.testing.assert_allclose(np.sqrt(np.diag(cfg.param_cov)),
                               [*np.radians(std[:3]), 1e-5, 2e-5])
    assert cfg.param_cov[0, 3] == pytest.approx(np.radians(0.5 * std[0] * std[3]))
    np.testing.assert_allclose(cfg.params, ROBOT.params("shared"))
    np.testing.assert_allclose(cfg.w_matrix, ROBOT.wheel_matrix())
    assert OdometryConfig.from_calibration(cal, consider=False).param_cov is None
    assert OdometryConfig.from_calibration(Calibration(ROBOT)).param_cov is None
    with pytest.raises(InputError, match="lacks"):
        OdometryConfig.from_calibration(Calibration(ROBOT, "shared", None, names[1:],
                                                    cov[1:, 1:]))
    notpsd = -np.eye(7)
    with pytest.raises(InputError, match="positive semi-definite"):
        OdometryConfig.from_calibration(Calibration(ROBOT, "shared", None, names, notpsd))


# --------------------------------------------------------------------------- consider
def test_consider_parameters_never_change_and_only_widen_the_covariance():
    cov = np.diag(np.r_[np.radians([0.2, 0.2, 0.2]) ** 2, 1e-5**2, 1e-4**2])
    cfg_c = OdometryConfig(ROBOT, "shared", cov)
    cfg_n = OdometryConfig.for_robot(ROBOT)
    fc, fn = make_filter(cfg_c), make_filter(cfg_n)
    assert fc.dim_x == fn.dim_x + 5
    dphi = ROBOT.wheel_matrix() @ np.array([0.3, 0.1, 0.8]) * 0.01
    for _ in range(300):
        fc.step(dphi, 0.01)
        fn.step(dphi, 0.01)
    np.testing.assert_array_equal(fc.state[cfg_c.n_est:], cfg_c.params)
    np.testing.assert_allclose(fc.P[cfg_c.n_est:, cfg_c.n_est:], cov, rtol=1e-9)
    np.testing.assert_allclose(fc.pose, fn.pose, atol=1e-12)  # same estimate
    extra = fc.pose_cov - fn.pose_cov
    assert np.linalg.eigvalsh(extra).min() > -1e-15
    assert np.trace(fc.pose_cov) > 1.5 * np.trace(fn.pose_cov)


def test_step_validates_its_input():
    f = make_filter(OdometryConfig.for_robot(ROBOT, gyro=GyroNoise()))
    with pytest.raises(InputError, match="3 finite"):
        f.step([0.0, 0.0], 0.01)
    with pytest.raises(InputError, match="3 finite"):
        f.step([0.0, np.nan, 0.0], 0.01)
    with pytest.raises(InputError, match="positive"):
        f.step([0.0, 0.0, 0.0], 0.0)
    with pytest.raises(InputError, match="gyro mean"):
        f.step([0.0, 0.0, 0.0], 0.01, np.inf, 0.005)
    with pytest.raises(InputError, match="start pose"):
        make_filter(OdometryConfig.for_robot(ROBOT), start_pose=(0.0, 0.0))


def test_a_gap_step_only_predicts():
    f = _turning_filter()
    p0 = f.P.copy()
    info = f.step(np.ones(3), 0.5, gap=True)
    assert info.gap and not info.gated.any()
    assert np.trace(f.pose_cov) > np.trace(p0[:3, :3]) + 1e-3
    assert f.z[0, 0] is None  # filterpy's "no measurement" bookkeeping
