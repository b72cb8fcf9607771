"""SE(2) algebra: identities, exp/log round trips (hypothesis), Jacobians vs central differences."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numdiff import numdiff
from scipy.spatial.transform import Rotation

from calib import se2

#: Central differences of functions whose third entry is an angle (poses, twists).
pose_numdiff = partial(numdiff, wrap=(2,))

finite = st.floats(-5.0, 5.0, allow_nan=False)
angle = st.floats(-3.0, 3.0, allow_nan=False)
pose = st.tuples(finite, finite, angle).map(np.array)
# Twists near zero and near pure rotation on purpose (jaxlie samples near identity).
tiny = st.floats(-1e-6, 1e-6, allow_nan=False)
twist = st.one_of(
    st.tuples(finite, finite, angle),
    st.tuples(finite, finite, tiny),
    st.tuples(tiny, tiny, angle),
).map(np.array)



@given(pose)
def test_inverse_composes_to_identity(p):
    np.testing.assert_allclose(se2.compose(se2.inverse(p), p), 0.0, atol=1e-12)
    np.testing.assert_allclose(se2.compose(p, se2.inverse(p)), 0.0, atol=1e-12)


@given(pose, pose)
def test_between_is_inverse_compose(a, b):
    np.testing.assert_allclose(se2.between(a, b), se2.compose(se2.inverse(a), b), atol=1e-12)
    back = se2.compose(a, se2.between(a, b))
    np.testing.assert_allclose(back[:2], b[:2], atol=1e-9)
    assert abs(se2.wrap_angle(back[2] - b[2])) < 1e-9


@given(twist)
def test_log_exp_round_trip(xi):
    np.testing.assert_allclose(se2.log(se2.exp(xi)), xi, atol=1e-9)


@given(pose)
def test_exp_log_round_trip(p):
    q = se2.exp(se2.log(p))
    np.testing.assert_allclose(q[:2], p[:2], atol=1e-9)
    assert abs(se2.wrap_angle(q[2] - p[2])) < 1e-9


def test_exp_is_the_exact_arc():
    # Driving forward at 1 m with a quarter turn traces a quarter circle of radius 2/pi.
    p = se2.exp([1.0, 0.0, np.pi / 2])
    rho = 2.0 / np.pi
    np.testing.assert_allclose(p, [rho, rho, np.pi / 2], atol=1e-12)


def test_exp_matches_fine_euler_integration():
    xi = np.array([0.3, -0.2, 1.1])
    n = 200_000
    inc = np.tile(xi / n, (n, 1))
    fine = se2.integrate([0, 0, 0], inc)[-1]
    np.testing.assert_allclose(se2.exp(xi), fine, atol=1e-9)


@settings(max_examples=50)
@given(twist)
def test_exp_jacobian(xi):
    np.testing.assert_allclose(se2.exp_jacobian(xi), pose_numdiff(se2.exp, xi), atol=1e-6)


@settings(max_examples=50)
@given(pose.filter(lambda p: abs(p[2]) < 2.9))
def test_log_jacobian(p):
    np.testing.assert_allclose(se2.log_jacobian(p), pose_numdiff(se2.log, p), atol=1e-5)


@settings(max_examples=50)
@given(pose, pose)
def test_between_jacobians(a, b):
    ja, jb = se2.between_jacobian(a, b)
    np.testing.assert_allclose(ja, pose_numdiff(lambda x: se2.between(x, b), a), atol=1e-6)
    np.testing.assert_allclose(jb, pose_numdiff(lambda x: se2.between(a, x), b), atol=1e-6)


@pytest.mark.parametrize("xi", [[0, 0, 0], [0, 0, 0.7], [1e-9, 0, 0], [0.1, 0.2, 1e-7]])
def test_jacobians_at_zero_twist_and_pure_rotation(xi):
    xi = np.array(xi, dtype=float)
    np.testing.assert_allclose(se2.exp_jacobian(xi), pose_numdiff(se2.exp, xi), atol=1e-7)
    p = se2.exp(xi)
    np.testing.assert_allclose(se2.log_jacobian(p), pose_numdiff(se2.log, p), atol=1e-7)


def test_integrate_equals_sequential_compose(rng):
    inc = rng.normal(scale=[0.01, 0.01, 0.05], size=(500, 3))
    start = np.array([1.0, -2.0, 0.5])
    out = se2.integrate(start, inc)
    p = start
    for k in range(inc.shape[0]):
        p = se2.compose(p, se2.exp(inc[k]))
    np.testing.assert_allclose(out[-1], p, atol=1e-10)
    assert out.shape == (501, 3)


def test_vectorised_shapes():
    a = np.zeros((7, 3))
    assert se2.compose(a, a).shape == (7, 3)
    assert se2.between_jacobian(a, a)[0].shape == (7, 3, 3)
    with pytest.raises(ValueError, match="length 3"):
        se2.exp(np.zeros((4, 2)))


@given(st.floats(-50.0, 50.0, allow_nan=False), st.floats(1e-3, 1e3))
def test_yaw_quaternion_round_trip(yaw, scale):
    q = se2.quaternion_from_yaw(yaw)
    assert q.shape == (4,)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    back = se2.yaw_from_quaternion(*(scale * q))  # normalised first: any scale gives the same
    assert -np.pi - 1e-12 <= back <= np.pi
    assert abs(se2.wrap_angle(back - yaw)) < 1e-9


def test_quaternion_from_yaw_shapes():
    assert se2.quaternion_from_yaw(np.zeros((5, 2))).shape == (5, 2, 4)
    np.testing.assert_allclose(se2.quaternion_from_yaw([0.0, np.pi]),
                               [[0, 0, 0, 1], [0, 0, 1, 0]], atol=1e-15)


@settings(max_examples=50)
@given(angle, st.floats(-1.2, 1.2), st.floats(-3.0, 3.0))
def test_yaw_of_a_tilted_quaternion_matches_scipy(yaw, pitch, roll):
    rot = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    assert abs(se2.yaw_from_quaternion(*rot.as_quat()) - yaw) < 1e-9


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (1e-12, 0.0, 0.0, 0.0),
                               (np.nan, 0.0, 0.0, 1.0)])
def test_yaw_of_zero_or_nan_quaternion_raises(q):
    with pytest.raises(ValueError, match="zero quaternion"):
        se2.yaw_from_quaternion(*q)
