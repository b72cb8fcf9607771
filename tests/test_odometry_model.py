"""The EKF's equations: every analytic Jacobian against central differences, the gate's deleted
residual against an explicit leave-one-out fit, the expanded Joseph form against the textbook one,
and the gyro's interval rate (exact for a linear rate; node and whole-log forms agree)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numdiff import numdiff

from calib import kinematics, se2
from calib.odometry import model
from calib.odometry.ekf import OdometryConfig
from calib.odometry.gyro import interval_rate, interval_rates
from calib.robot import Robot

finite = st.floats(-3.0, 3.0, allow_nan=False)
tiny = st.floats(-1e-7, 1e-7, allow_nan=False)
# Twists near zero and pure rotation on purpose, as in tests/test_se2.py.
twists = st.one_of(st.tuples(finite, finite, finite), st.tuples(finite, finite, tiny),
                   st.tuples(tiny, tiny, finite), st.tuples(tiny, tiny, tiny))
poses = st.tuples(finite, finite, st.floats(-3.1, 3.1))
LAYOUT = model.StateLayout(n_wheels=3, gyro=True)
ACCEL = np.array([0.25, 0.25, 4.0])


def _state(pose, twist, rng_seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(rng_seed)
    s = rng.normal(0.0, 1e-4, LAYOUT.n_est)
    s[model.POSE] = pose
    s[model.TWIST] = twist
    s[model.BIAS] = 0.01
    return s


@settings(max_examples=40, deadline=None)
@given(poses, poses)
def test_compose_jacobians_match_central_differences(a, b):
    a, b = np.array(a), np.array(b)
    ja, jb = model.compose_jacobians(a, b)
    np.testing.assert_allclose(ja, numdiff(lambda u: se2.compose(u, b), a, wrap=(2,)),
                               atol=1e-7)
    np.testing.assert_allclose(jb, numdiff(lambda u: se2.compose(a, u), b, wrap=(2,)),
                               atol=1e-7)


@settings(max_examples=60, deadline=None)
@given(poses, twists, st.floats(1e-3, 0.2))
def test_prediction_jacobian_matches_central_differences(pose, twist, dt):
    s = _state(pose, twist)
    _, f, _ = model.predict_model(s, dt, LAYOUT, ACCEL, 1e-8, 1e-9)

    def g(u):
        return model.predict_model(u, dt, LAYOUT, ACCEL, 1e-8, 1e-9)[0]

    np.testing.assert_allclose(f, numdiff(g, s, wrap=(2,)), atol=2e-6)


@settings(max_examples=40, deadline=None)
@given(poses, twists, st.floats(1e-3, 0.2))
def test_process_noise_is_the_twist_step_through_its_jacobian(pose, twist, dt):
    """Q = G diag(sigma_a^2 dt) G^T with G the derivative of the new state by the twist step."""
    s = _state(pose, twist)
    _, _, q = model.predict_model(s, dt, LAYOUT, ACCEL, 2e-8, 3e-9)
    ne = LAYOUT.n_est

    def after_step(w):
        u = s.copy()
        u[model.TWIST] += w
        return model.predict_model(u, dt, LAYOUT, ACCEL, 0.0, 0.0)[0]

    g = numdiff(after_step, np.zeros(3), wrap=(2,))
    expect = g @ np.diag(ACCEL * dt) @ g.T
    expect[model.BIAS, model.BIAS] += 2e-8 * dt
    cur = np.arange(LAYOUT.e_cur.start, LAYOUT.e_cur.stop)
    expect[cur, cur] += 3e-9
    np.testing.assert_allclose(q, expect, atol=1e-9 * max(1.0, np.abs(expect).max()))
    assert q.shape == (ne, ne)
    assert np.linalg.eigvalsh(q).min() > -1e-15


def test_prediction_integrates_the_exact_arc_and_shifts_the_quantisation_errors():
    s = _state((0.3, -0.2, 3.1), (0.4, -0.1, 2.0))
    new, _, _ = model.predict_model(s, 0.05, LAYOUT, ACCEL, 0.0, 0.0)
    np.testing.assert_allclose(new[model.POSE],
                               se2.compose(s[model.POSE], se2.exp(s[model.TWIST] * 0.05)))
    assert -np.pi <= new[2] < np.pi  # crossed +pi and wrapped
    np.testing.assert_array_equal(new[LAYOUT.e_prev], s[LAYOUT.e_cur])
    np.testing.assert_array_equal(new[LAYOUT.e_cur], 0.0)


@pytest.mark.parametrize("model_name", ["shared", "per-wheel"])
def test_measurement_jacobians_match_central_differences(model_name):
    robot = Robot.nominal_omr4().with_params(
        "per-wheel", [0.02, -0.03, 0.01, 0.0401, 0.0398, 0.04, 0.2, 0.201, 0.199])
    pm = kinematics.ParamModel.named(model_name)
    cfg = OdometryConfig(robot, model_name, np.eye(pm.size) * 1e-8)
    s = _state((1.0, 2.0, 0.5), (0.3, -0.2, 1.1))
    dt = 0.01
    _, hs, hp = model.measurement_model(s, dt, LAYOUT, cfg.w_matrix, cfg.dw_dp)
    np.testing.assert_allclose(
        hs, numdiff(lambda u: model.measurement_model(u, dt, LAYOUT, cfg.w_matrix, None)[0], s),
        atol=1e-8)

    def h_of_p(p):
        alpha, radius, arm = pm.expand(p)
        w = kinematics.wheel_matrix(robot.beta, alpha, radius, arm)
        return model.measurement_model(s, dt, LAYOUT, w, None)[0]

    assert hp is not None
    np.testing.assert_allclose(hp, numdiff(h_of_p, cfg.params, h=1e-7), rtol=1e-6, atol=1e-9)


def test_measurement_predicts_increments_of_the_wheel_matrix():
    robot = Robot.nominal_omr4()
    cfg = OdometryConfig.for_robot(robot)
    s = _state((0.0, 0.0, 0.0), (0.2, 0.1, 0.5))
    h, _, _ = model.measurement_model(s, 0.02, LAYOUT, cfg.w_matrix, None)
    expect = kinematics.inverse_kinematics(robot.wheel_matrix(), s[model.TWIST]) * 0.02
    expect = expect + s[LAYOUT.e_cur] - s[LAYOUT.e_prev]
    np.testing.assert_allclose(h[:3], expect)
    assert h[3] == pytest.approx(s[5] + s[model.BIAS])


def test_wheel_variance_is_the_slip_over_the_interval():
    """1 % slip per 1 ms over 10 ms: the increment's std is 1 % / sqrt(10) of it."""
    var = model.wheel_variance(np.array([0.1, -0.2, 0.0]), 0.01, 0.01, 1e-3)
    np.testing.assert_allclose(np.sqrt(var), [0.1 * 0.01 / np.sqrt(10), 0.2 * 0.01 / np.sqrt(10),
                                              0.0])
    # shorter than the slip's time step: one slip value
    assert model.wheel_variance(np.array([0.1]), 5e-4, 0.01, 1e-3)[0] == pytest.approx(1e-6)


def _random_problem(rng, m=4, d=9):
    a = rng.normal(size=(d, d))
    p = a @ a.T / d
    h = rng.normal(size=(m, d))
    r = rng.uniform(0.1, 1.0, m)
    s = h @ p @ h.T + np.diag(r)
    return p, h, r, s


def test_gate_statistic_is_the_leave_one_out_residual():
    rng = np.random.default_rng(1)
    p, h, r, s = _random_problem(rng)
    y = rng.normal(size=4)
    _, _, _, d2 = model.gate_measurements(y, s, r, 1e9, tested=3)
    for i in range(3):
        keep = [j for j in range(4) if j != i]
        # posterior from the other rows, then predict row i
        k = p @ h[keep].T @ np.linalg.inv(s[np.ix_(keep, keep)])
        x_post = k @ y[keep]
        p_post = p - k @ h[keep] @ p
        resid = y[i] - h[i] @ x_post
        var = h[i] @ p_post @ h[i] + r[i]
        assert d2[i] == pytest.approx(resid**2 / var, rel=1e-9)


def test_gate_down_weights_the_outlier_onto_the_threshold():
    rng = np.random.default_rng(2)
    p, h, r, s = _random_problem(rng)
    y = rng.normal(size=4) * 0.1
    y[1] += 25.0  # wheel 2 slips
    thr = 15.1
    r2, s2, gated, d2 = model.gate_measurements(y, s, r, thr, tested=3)
    assert gated.tolist() == [False, True, False]
    assert d2[1] > thr
    assert r2[1] > r[1] and np.array_equal(np.delete(r2, 1), np.delete(r, 1))
    np.testing.assert_allclose(s2, h @ p @ h.T + np.diag(r2))
    _, _, _, after = model.gate_measurements(y, s2, r2, 1e9, tested=3)
    assert after[1] == pytest.approx(thr, rel=1e-9)
    # batched: the same per entry
    rb, sb, gb, db = model.gate_measurements(np.stack([y, y * 0.0]), np.stack([s, s]),
                                             np.stack([r, r]), thr, tested=3)
    np.testing.assert_allclose(rb[0], r2)
    np.testing.assert_allclose(sb[0], s2)
    np.testing.assert_allclose(db[0], d2)
    np.testing.assert_array_equal(rb[1], r)
    assert gb[0].tolist() == [False, True, False] and not gb[1].any()


def test_the_gate_sets_aside_a_gyro_reading_the_wheels_contradict():
    """All four entries tested: an outlier in the last one (the gyro) is the one gated."""
    rng = np.random.default_rng(2)
    _, _, r, s = _random_problem(rng)
    y = rng.normal(size=4) * 0.1
    y[3] += 25.0
    thr = 15.1
    r2, _, gated, d2 = model.gate_measurements(y, s, r, thr)
    assert gated.tolist() == [False, False, False, True] and d2[3] == d2.max() > thr
    assert r2[3] > r[3] and np.array_equal(r2[:3], r[:3])
    # tested=3 leaves the gyro as given
    _, _, g3, _ = model.gate_measurements(y, s, r, thr, tested=3)
    assert g3.shape == (3,)


def test_expanded_joseph_form_is_the_joseph_form_and_consider_entries_stay():
    rng = np.random.default_rng(3)
    p, h, r, s = _random_problem(rng)
    x = rng.normal(size=9)
    y = rng.normal(size=4)
    ne = 6
    pht = p @ h.T
    x_new, p_new, k = model.schmidt_joseph_update(x, p, pht, s, y, ne)
    kk = pht @ np.linalg.inv(s)
    kk[ne:] = 0.0
    ikh = np.eye(9) - kk @ h
    expect = ikh @ p @ ikh.T + kk @ np.diag(r) @ kk.T
    np.testing.assert_allclose(k, kk)
    np.testing.assert_allclose(p_new, expect, atol=1e-12)
    np.testing.assert_array_equal(x_new[ne:], x[ne:])
    np.testing.assert_allclose(p_new[ne:, ne:], p[ne:, ne:], atol=1e-12)
    assert -np.pi <= x_new[2] < np.pi


def test_interval_rate_is_exact_for_a_linear_rate():
    rate = lambda t: 0.3 + 2.0 * t  # noqa: E731
    stamps = np.array([0.0012, 0.0061, 0.0098, 0.0143, 0.0207])
    knots = [(s, rate(s)) for s in stamps]
    mean, spacing = interval_rate(0.005, 0.015, knots)
    assert mean == pytest.approx(rate(0.010), rel=1e-12)  # the middle of the interval
    assert spacing == pytest.approx((0.0207 - 0.0012) / 4)
    # a 200 Hz gyro on 100 Hz encoders: the plain mean of the samples inside the interval
    # would date it 2.5 ms late; the interpolant's mean is on time
    aligned = [(s, rate(s)) for s in (0.0, 0.005, 0.010, 0.015, 0.020)]
    mean, spacing = interval_rate(0.005, 0.015, aligned[1:4])
    assert mean == pytest.approx(rate(0.010), rel=1e-12)
    assert spacing == pytest.approx(0.005)
    plain = np.mean([v for s, v in aligned if 0.005 < s <= 0.015])
    assert plain - rate(0.010) == pytest.approx(2.0 * 0.0025)
    assert interval_rate(0.005, 0.015, [(0.001, 1.0)]) is None  # not bracketed, no sample


def test_interval_rates_of_a_log_agree_with_the_per_interval_form():
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.008, 0.012, 200))
    g = np.sort(rng.uniform(t[0] - 0.02, t[-1] + 0.02, 300))
    g = g[np.r_[True, np.diff(g) > 1e-6]]
    g = np.concatenate([g[:100], g[130:]])  # a dropout longer than an encoder interval
    g[50] = t[40]  # a sample exactly on an encoder stamp
    g = np.sort(g)
    z = np.sin(3.0 * g) + rng.normal(0.0, 0.01, g.size)
    mean, spacing = interval_rates(t, g, z)
    for k in range(t.size - 1):
        t0, t1 = t[k], t[k + 1]
        t2 = t[k + 2] if k + 2 < t.size else np.inf
        anchor = [(g[j], z[j]) for j in np.flatnonzero(g <= t0)[-1:]]
        inside = [(g[j], z[j]) for j in np.flatnonzero((g > t0) & (g <= t1))]
        later = np.flatnonzero((g > t1) & (g <= t2))[:1]
        closing = [] if inside and inside[-1][0] == t1 else [(g[j], z[j]) for j in later]
        ref = interval_rate(t0, t1, anchor + inside + closing)
        if ref is None:
            assert spacing[k] == 0.0
        else:
            assert mean[k] == pytest.approx(ref[0], abs=1e-12)
            assert spacing[k] == pytest.approx(ref[1], abs=1e-15)
    assert np.count_nonzero(spacing == 0.0) >= 1  # the dropout leaves intervals without
