"""Power study (seed Fig. 6): demands, limits, consistency with the dynamic mode, verdict."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import InputError
from calib.robot import Robot
from sim.dynamic import DynamicParams, mass_matrix, simulate_dynamic
from sim.motor import RPM
from sim.power import (
    LIMIT_NAMES,
    PowerLimits,
    design_verdict,
    max_admissible_accel,
    max_admissible_speed,
    power_study,
    wheel_demand,
)

ROBOT = Robot.nominal_omr4()
PARAMS = DynamicParams.omr4()
LIMITS = PowerLimits.from_params(PARAMS)
SKEWED = ROBOT.with_params("shared", [0.03, -0.02, 0.015, 0.04, 0.2])


def test_gentle_point_is_admissible_and_a_hard_one_is_not() -> None:
    study = power_study(ROBOT, PARAMS, [1.0, 3.0], [0.5, 3.0], np.arange(0, 360, 15))
    assert np.all(study.admissible[0, 0])  # 1 m/s, 0.5 m/s^2: fine in every direction
    assert not np.any(study.admissible[1, 1])  # 3 m/s, 3 m/s^2: nowhere
    assert study.ratios.shape == (2, 2, 24, 3, 5)
    assert np.max(study.worst_ratio[0, 0]) < 0.8
    assert np.min(study.worst_ratio[1, 1]) > 2.0


def test_cruise_demand_equals_the_dynamic_steady_state() -> None:
    res = simulate_dynamic([0.0, 5.0], [[1.2, 0.5, 0], [1.2, 0.5, 0]], ROBOT, ROBOT, PARAMS)
    speed, phi = np.hypot(1.2, 0.5), np.arctan2(0.5, 1.2)
    d = wheel_demand(speed, 0.0, phi, ROBOT, PARAMS)
    np.testing.assert_allclose(d.motor_current_a, res.motor_current[-1], rtol=1e-6)
    np.testing.assert_allclose(d.motor_voltage_v, res.motor_voltage[-1], rtol=1e-6)
    np.testing.assert_allclose(d.motor_speed_rpm, res.motor_speed_rpm[-1], rtol=1e-6)


@pytest.mark.parametrize("robot", [ROBOT, SKEWED], ids=["nominal", "skewed"])
@pytest.mark.parametrize("a", [1.8, -1.8], ids=["accelerating", "braking"])
def test_accelerating_demand_inverts_the_dynamic_equations(robot: Robot, a: float) -> None:
    v, phi = 1.5, np.radians(47.0)
    d = wheel_demand(v, a, phi, robot, PARAMS)
    mot, g = PARAMS.motor, PARAMS.gear
    motoring = d.wheel_torque_nm * d.wheel_rate_rad_s >= 0
    assert np.all(motoring) == (a > 0)  # braking drives the gears back
    eta = g.efficiency_factor(motoring)
    w_mat = robot.wheel_matrix()
    rhs = w_mat.T @ (eta * g.ratio * mot.torque_constant_nm_per_a * d.motor_current_a
                     - PARAMS.wheel_side_friction(motoring) * d.wheel_rate_rad_s)
    nud = np.linalg.solve(mass_matrix(robot, PARAMS, motoring), rhs)
    np.testing.assert_allclose(nud, a * np.array([np.cos(phi), np.sin(phi), 0.0]), atol=1e-10)
    # energy: electrical = copper + mechanical output at the shaft + rotor friction/inertia
    copper = mot.resistance_ohm * d.motor_current_a**2
    wm = d.motor_speed_rpm * RPM
    np.testing.assert_allclose(d.electrical_power_w,
                               copper + mot.torque_constant_nm_per_a * d.motor_current_a * wm)


def test_cruise_is_limited_by_the_gear_input_speed() -> None:
    vmax = max_admissible_speed(ROBOT, PARAMS, 0.0, [0.0, 30.0], resolution=1e-5)
    # along a wheel (0 deg) that wheel turns v/r; 30 deg off, cos 30 of it
    v_gear = 8000.0 * RPM * 0.04 / 14.0
    np.testing.assert_allclose(vmax, [v_gear, v_gear / np.cos(np.radians(30))], atol=2e-5)
    study = power_study(ROBOT, PARAMS, [2.5], [0.0], [0.0])
    assert LIMIT_NAMES[int(study.binding_limit[0, 0, 0])] == "gear input speed"


def test_acceleration_from_rest_is_limited_by_the_continuous_torque() -> None:
    amax = max_admissible_accel(ROBOT, PARAMS, 0.0, [0.0, 30.0])
    assert 1.0 < amax.min() < amax.max() < 1.3
    hard = max_admissible_accel(ROBOT, PARAMS, 0.0, [0.0, 30.0], hard_only=True)
    assert np.all(hard > 10.0)  # the voltage would allow far more (traction is not modelled)
    study = power_study(ROBOT, PARAMS, [0.0], [1.5], [0.0])
    assert LIMIT_NAMES[int(study.binding_limit[0, 0, 0])] == "motor torque"


def test_omr4_design_targets_are_not_feasible() -> None:
    v = design_verdict(ROBOT, PARAMS)  # 10 km/h and 2 m/s^2
    assert not np.any(v.admissible) and not np.any(v.admissible_hard)
    w = v.worst
    assert w["motor torque"]["motor_torque_mnm"] == pytest.approx(166.2, abs=0.5)
    assert w["gear input speed"]["motor_speed_rpm"] == pytest.approx(9284.0, abs=1.0)
    assert w["supply voltage"]["voltage_v"] == pytest.approx(45.4, abs=0.2)
    assert w["gear output torque"]["margin"] > 0.4  # the gearhead itself is strong enough
    d = v.to_dict()
    assert d["feasible_in_all_directions"] is False and d["admissible_direction_ranges_deg"] == []
    # a slower design point is feasible everywhere and reports positive margins
    ok = design_verdict(ROBOT, PARAMS, 1.5, 0.8)
    assert ok.feasible_in_all_directions
    assert ok.direction_ranges() == [(0.0, 359.0)]
    assert all(ok.worst[n]["margin"] > 0 for n in LIMIT_NAMES)


def test_skew_breaks_the_60_degree_symmetry() -> None:
    d = np.arange(0.0, 360.0, 60.0)
    sym = design_verdict(ROBOT, PARAMS, 2.0, 1.0).limit_ratio
    skew = design_verdict(SKEWED, PARAMS, 2.0, 1.0).limit_ratio
    assert np.ptp(sym[d.astype(int)], axis=0).max() < 1e-9
    assert np.ptp(skew[d.astype(int)], axis=0).max() > 1e-3


def test_bad_grids_raise_input_error() -> None:
    with pytest.raises(InputError):
        power_study(ROBOT, PARAMS, [-1.0], [0.0], [0.0])
    with pytest.raises(InputError):
        power_study(ROBOT, PARAMS, [], [0.0], [0.0])
    with pytest.raises(InputError):
        wheel_demand(np.nan, 0.0, 0.0, ROBOT, PARAMS)
    with pytest.raises(InputError):
        design_verdict(ROBOT, PARAMS, direction_step_deg=0.0)
