"""The wheel matrix against the seed's equations, OptiOdom's J, round trips and Jacobians."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numdiff import numdiff

from calib import kinematics as k
from calib.robot import Robot

SQ3 = np.sqrt(3.0)
BETA = np.radians([0.0, 120.0, 240.0])


def seed_eq2(L: float) -> np.ndarray:
    """The seed's eq. 2: the geometry matrix A of OMR IV (all arms equal)."""
    return np.array([[1.0, 0.0, L], [-0.5, SQ3 / 2, L], [-0.5, -SQ3 / 2, L]])


def seed_eq3(theta: float) -> np.ndarray:
    """The seed's eq. 3: world to body rotation R(theta)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def seed_eq17(alpha: np.ndarray, r: float) -> np.ndarray:
    """The seed's eq. 17 as printed (third column ``-cos(alpha_i) r``)."""
    a1, a2, a3 = alpha
    return np.array(
        [
            [np.cos(a1), -np.sin(a1), -np.cos(a1) * r],
            [-np.cos(np.pi / 3 + a2), np.sin(np.pi / 3 + a2), -np.cos(a2) * r],
            [-np.cos(np.pi / 3 - a3), -np.sin(np.pi / 3 - a3), -np.cos(a3) * r],
        ]
    )


def test_zero_skew_reproduces_seed_eq1_to_3(rng):
    r, L = 0.04, 0.2
    w = k.wheel_matrix(BETA, np.zeros(3), np.full(3, r), np.full(3, L))
    np.testing.assert_allclose(w, seed_eq2(L) / r, atol=1e-12)
    # Eq. 1: wheel rates from the world velocity through R(theta).
    for _ in range(5):
        theta = rng.uniform(-np.pi, np.pi)
        xdot = rng.normal(size=3)
        body = seed_eq3(theta) @ xdot
        np.testing.assert_allclose(
            k.inverse_kinematics(w, body), (1 / r) * seed_eq2(L) @ seed_eq3(theta) @ xdot,
            atol=1e-12,
        )


def test_skew_reproduces_seed_eq17_with_misprint_fix():
    r, L = 0.04, 0.2
    alpha = np.radians([1.5, -2.0, 0.7])
    ours = k.wheel_matrix(BETA, alpha, np.full(3, r), np.full(3, L)) * r
    printed = seed_eq17(alpha, r)
    # Columns 1-2 agree as printed.
    np.testing.assert_allclose(ours[:, :2], printed[:, :2], atol=1e-12)
    # Column 3: r is a misprint for L, and the sign is the opposite spin convention.
    fixed = printed.copy()
    fixed[:, 2] = -printed[:, 2] * (L / r)
    np.testing.assert_allclose(ours, fixed, atol=1e-12)
    # Without the fix the printed column is dimensionally and numerically wrong.
    assert not np.allclose(ours[:, 2], printed[:, 2])


def test_optiodom_matrix_J():
    # OptiOdom's omni3 J maps wheel arc lengths (pi D ticks / (n Ce), counter sign) to the
    # body displacement (their simulateRobot_omni3.m).
    robot = Robot.optiodom_omni3()
    L = 0.195
    J = np.array(
        [
            [-SQ3 / 3, SQ3 / 3, 0.0],
            [-1 / 3, -1 / 3, 2 / 3],
            [-1 / (3 * L), -1 / (3 * L), -1 / (3 * L)],
        ]
    )
    ticks = np.array([[120.0, -40.0, 77.0]])
    arc = ticks * np.pi * 0.102 / robot.ticks_per_rev
    ours = k.forward_kinematics(
        robot.wheel_matrix(), k.ticks_to_angles(ticks, robot.ticks_per_rev, robot.encoder_sign)
    )
    np.testing.assert_allclose(ours[0], J @ arc[0], atol=1e-15)
    # Equivalently: J = F diag(sign) / r.
    f = k.forward_matrix(robot.wheel_matrix())
    np.testing.assert_allclose(f * robot.encoder_sign / robot.radius, J, atol=1e-12)


params = st.tuples(
    st.lists(st.floats(-0.08, 0.08), min_size=3, max_size=3),
    st.lists(st.floats(0.02, 0.08), min_size=3, max_size=3),
    st.lists(st.floats(0.1, 0.3), min_size=3, max_size=3),
)
twists = st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3)


@given(params, twists)
def test_forward_inverse_round_trip(p, tw):
    alpha, radius, arm = map(np.array, p)
    w = k.wheel_matrix(BETA, alpha, radius, arm)
    rates = k.inverse_kinematics(w, np.array(tw))
    np.testing.assert_allclose(k.forward_kinematics(w, rates), tw, atol=1e-9)


@given(params)
def test_wheel_matrix_jacobian(p):
    alpha, radius, arm = map(np.array, p)
    q = np.concatenate([alpha, radius, arm])
    jac = k.wheel_matrix_jacobian(BETA, alpha, radius, arm)
    num = numdiff(lambda v: k.wheel_matrix(BETA, v[:3], v[3:6], v[6:]), q, h=1e-7)
    np.testing.assert_allclose(jac, num, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(
    "phi",
    [
        [[0.0, 0.0, 0.0]],  # zero twist
        [[0.3, 0.3, 0.3]],  # pure rotation
        [[0.5, -0.2, 0.1], [1e-9, 2e-9, -1e-9]],
    ],
)
def test_forward_kinematics_jacobian(phi):
    phi = np.array(phi)
    alpha, radius, arm = np.radians([1.0, -2.0, 0.5]), np.array([0.04, 0.041, 0.039]), \
        np.array([0.2, 0.21, 0.19])
    q = np.concatenate([alpha, radius, arm])
    xi, jac = k.forward_kinematics_jacobian(BETA, alpha, radius, arm, phi)
    np.testing.assert_allclose(xi, k.forward_kinematics(k.wheel_matrix(BETA, alpha, radius, arm),
                                                        phi))
    num = numdiff(lambda v: k.forward_kinematics(k.wheel_matrix(BETA, v[:3], v[3:6], v[6:]),
                                                 phi), q, h=1e-7)
    np.testing.assert_allclose(jac, num, rtol=1e-6, atol=1e-9)


def test_param_models_expand_and_reduce():
    shared = k.ParamModel.shared()
    p = np.array([0.01, -0.02, 0.03, 0.04, 0.2])
    alpha, radius, arm = shared.expand(p)
    np.testing.assert_allclose(radius, 0.04)
    np.testing.assert_allclose(arm, 0.2)
    np.testing.assert_allclose(shared.reduce(alpha, radius, arm), p)
    per = k.ParamModel.per_wheel()
    assert per.size == 9 and shared.size == 5
    assert per.names[3] == "radius_1" and shared.names[-1] == "arm"
    with pytest.raises(ValueError, match="unknown model"):
        k.ParamModel.named("bogus")


def test_dead_reckon_straight_line():
    robot = Robot.nominal_omr4()
    # 1 m forward: wheel angles W @ (1, 0, 0), in ticks.
    phi = k.inverse_kinematics(robot.wheel_matrix(), [1.0, 0.0, 0.0])
    ticks = k.angles_to_ticks(np.tile(phi / 100, (100, 1)), robot.ticks_per_rev,
                              robot.encoder_sign)
    poses = k.dead_reckon(robot.wheel_matrix(), ticks, robot.ticks_per_rev, robot.encoder_sign)
    np.testing.assert_allclose(poses[-1], [1.0, 0.0, 0.0], atol=1e-12)
    assert poses.shape == (101, 3)


def test_dead_reckon_continuous_heading_over_three_turns():
    robot = Robot.nominal_omr4()
    # Three turns on the spot in 300 steps, with a little forward motion so x, y move too.
    step = k.inverse_kinematics(robot.wheel_matrix(), [0.01, 0.0, 6 * np.pi / 300])
    ticks = k.angles_to_ticks(np.tile(step, (300, 1)), robot.ticks_per_rev, robot.encoder_sign)
    start = [0.5, -0.2, 3.0]
    wrapped = k.dead_reckon(robot.wheel_matrix(), ticks, robot.ticks_per_rev,
                            robot.encoder_sign, start)
    cont = k.dead_reckon(robot.wheel_matrix(), ticks, robot.ticks_per_rev, robot.encoder_sign,
                         start, continuous_heading=True)
    np.testing.assert_allclose(cont[:, 2], 3.0 + np.arange(301) * 6 * np.pi / 300, atol=1e-12)
    assert np.all(np.abs(wrapped[:, 2]) <= np.pi)
    np.testing.assert_array_equal(cont[:, :2], wrapped[:, :2])
    np.testing.assert_allclose(np.cos(cont[:, 2] - wrapped[:, 2]), 1.0, atol=1e-12)
    assert cont[0].tolist() == start
