"""Choosing the model from the data, flagging a misfit, and refusing implausible results.

Synthetic 45 s runs: a robot whose wheels differ (the simulator's default draw), a robot with one
radius and one arm, and one log with its poses in millimetres. The no-flag calibrations use the
``auto`` estimator (which keeps ``graph`` on these white-noise logs) with the marker offset, as
``omnical calibrate`` does on mocap.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from calib.errors import EstimateUnreliable
from calib.estimate import EstimationOptions, calibrate
from calib.estimate.api import check_plausible
from calib.estimate.model_select import WALD_LEVEL, contrasts, expected_outlier_share
from calib.estimate.problem import prepare_runs
from calib.robot import Robot
from sim.kinematic import SlipSettings
from sim.sensors import SensorSettings, simulate_run
from sim.trajectories import exciting
from sim.truth import draw_truth
from sim.validation import shared_truth

NOMINAL = Robot.nominal_omr4()
DURATION_S = 45.0
AUTO = EstimationOptions(model="auto", marker_offset=True)


def _simulate(truth: Robot, rng: np.random.Generator):
    return simulate_run(NOMINAL, truth, exciting(rng, duration_s=DURATION_S), DURATION_S, rng,
                        SensorSettings(), SlipSettings(slip_sigma=0.01))


def _z(result, truth: Robot) -> np.ndarray:
    """Error over reported std of every per-wheel value (skew, radius, arm of each wheel)."""
    cal = result.calibration
    out = []
    for w, t, s in zip(cal.robot.wheels, truth.wheels, cal.std, strict=True):
        out += [(w.skew_deg - t.skew_deg) / s["skew_deg"],
                (w.radius_m - t.radius_m) / s["radius_m"], (w.arm_m - t.arm_m) / s["arm_m"]]
    return np.array(out)


@pytest.fixture(scope="module")
def per_wheel_robot():
    rng = np.random.default_rng(11)
    truth = draw_truth(NOMINAL, rng).robot
    return truth, _simulate(truth, rng)


@pytest.fixture(scope="module")
def shared_robot():
    rng = np.random.default_rng(12)
    truth = shared_truth(NOMINAL, rng)
    return truth, _simulate(truth, rng)


@pytest.fixture(scope="module")
def auto_on_per_wheel(per_wheel_robot):
    _, res = per_wheel_robot
    return calibrate([res.log], NOMINAL, AUTO, "auto")


@pytest.fixture(scope="module")
def auto_on_shared(shared_robot):
    _, res = shared_robot
    return calibrate([res.log], NOMINAL, AUTO, "auto")


def test_chi2_thresholds_are_the_documented_ones():
    assert chi2.ppf(WALD_LEVEL, 2) == pytest.approx(13.8, abs=0.05)
    assert chi2.ppf(WALD_LEVEL, 4) == pytest.approx(18.5, abs=0.05)
    # The graph back end counts 3-vector factors beyond k = 3 sigma: P(chi^2_3 > 9).
    assert expected_outlier_share("graph", 3.0) == pytest.approx(0.0293, abs=5e-5)
    assert expected_outlier_share("lsq", 3.0) == pytest.approx(0.0027, abs=5e-5)
    assert expected_outlier_share("graph", np.inf) == 0.0


def test_contrasts_with_marker_test_radii_only_without_also_arms(per_wheel_robot):
    _, res = per_wheel_robot
    _, layout = prepare_runs([res.log], NOMINAL, EstimationOptions(model="per-wheel"))
    p = np.zeros(layout.size)
    p[: layout.n_model] = NOMINAL.params("per-wheel")
    with_marker, what = contrasts(layout, p, NOMINAL.beta, marker=True)
    assert with_marker.shape == (2, 9) and what == "radius differences"
    without, what = contrasts(layout, p, NOMINAL.beta, marker=False)
    assert without.shape == (4, 9) and "arm" in what
    # Equal radii and arms satisfy every contrast.
    assert np.allclose(without @ p, 0.0, atol=1e-12)


def test_auto_picks_per_wheel_when_the_wheels_differ(per_wheel_robot, auto_on_per_wheel):
    truth, _ = per_wheel_robot
    result = auto_on_per_wheel
    sel = result.calibration.fit["model_selection"]
    assert result.calibration.model == "per-wheel" and sel["chosen"] == "per-wheel"
    assert sel["statistic"] > sel["threshold"] == pytest.approx(13.8, abs=0.05)
    assert sel["dof"] == 2 and "differ" in sel["why"]
    assert not result.calibration.fit["misfit"]["flagged"]
    est = result.calibration.fit["estimator_selection"]
    assert est["chosen"] == result.calibration.fit["estimator"] == "graph"
    assert 1.0 <= est["graph_std_inflation"] <= est["threshold"]
    # The per-wheel model carries no marker offset, and says so.
    assert not result.layout.marker
    assert any("marker" in n and "per-wheel" in n for n in result.calibration.fit["notes"])
    z = _z(result, truth)
    assert np.all(np.abs(z) < 3.0), z


def test_auto_keeps_the_shared_precision_on_a_shared_robot(shared_robot, auto_on_shared):
    truth, res = shared_robot
    auto = auto_on_shared
    sel = auto.calibration.fit["model_selection"]
    assert auto.calibration.model == "shared" and sel["chosen"] == "shared"
    assert sel["statistic"] <= sel["threshold"]
    assert auto.layout.marker  # the shared model takes the marker offset
    forced = calibrate([res.log], NOMINAL, replace(AUTO, model="shared"), "graph")
    assert forced.calibration.model == "shared" and "model_selection" not in \
        forced.calibration.fit
    sd_auto = np.sqrt(np.diag(auto.solution.covariance))
    sd_forced = np.sqrt(np.diag(forced.solution.covariance))
    assert np.allclose(sd_auto, sd_forced, rtol=0.1), sd_auto / sd_forced
    z = _z(auto, truth)
    assert np.all(np.abs(z) < 3.0), z


def test_forced_shared_on_differing_wheels_is_flagged_and_inflated(per_wheel_robot):
    _, res = per_wheel_robot
    lines: list[str] = []
    result = calibrate([res.log], NOMINAL, replace(AUTO, model="shared", compare_models=True),
                       "graph", lines.append)
    fit = result.calibration.fit
    assert result.calibration.model == "shared"
    assert fit["model_selection"]["statistic"] > fit["model_selection"]["threshold"]
    assert "forced" in fit["model_selection"]["why"]
    misfit = fit["misfit"]
    assert misfit["flagged"] and misfit["reasons"]
    assert misfit["outlier_share"] > misfit["outlier_bound"] or \
        misfit["variance_factor"] > misfit["variance_bound"]
    assert max(misfit["std_inflation"].values()) > 2.0
    assert any(line.startswith("warning: the model does not fit") for line in lines)
    assert any("the wheels differ" in line for line in lines)
    # The inflation is in the reported std.
    infl = np.array(list(misfit["std_inflation"].values()))
    info_sd = np.sqrt(np.diag(np.linalg.pinv(result.solution.information)))
    sd = np.sqrt(np.diag(result.solution.covariance))
    assert np.all(sd >= 0.99 * info_sd * infl)


def test_unit_mistakes_in_the_log_are_named_not_calibrated(shared_robot):
    _, res = shared_robot
    log = res.log
    gt = log.gt_pose.copy()
    gt[:, :2] *= 1000.0
    with pytest.raises(EstimateUnreliable, match="millimetres read as metres"):
        calibrate([replace(log, gt_pose=gt)], NOMINAL, AUTO, "graph")
    # Wheel angles in degrees where radians are expected (ticks 57.3 times too many).
    ticks = np.round(log.ticks * np.degrees(1.0)).astype(log.ticks.dtype)
    with pytest.raises(EstimateUnreliable, match="degrees read as radians"):
        calibrate([replace(log, ticks=ticks)], NOMINAL, AUTO, "graph")


@pytest.mark.parametrize(("radius", "arm", "words"), [
    (1.0 / np.degrees(1.0), 1.0, "degrees read as radians"),
    (1000.0, 1000.0, "millimetres read as metres"),
    (12288 / 28000, 1.0, "ticks_per_rev"),
    (1.0, 1.7, "check the units"),
])
def test_plausibility_names_the_unit_mistake(radius, arm, words):
    fitted = replace(NOMINAL, wheels=tuple(
        replace(w, radius_m=w.radius_m * radius, arm_m=w.arm_m * arm) for w in NOMINAL.wheels))
    with pytest.raises(EstimateUnreliable, match=words):
        check_plausible(NOMINAL, fitted)


def test_plausibility_passes_a_robot_near_the_nominal_one():
    fitted = replace(NOMINAL, wheels=tuple(
        replace(w, radius_m=w.radius_m * 1.2, arm_m=w.arm_m * 0.8) for w in NOMINAL.wheels))
    check_plausible(NOMINAL, fitted)
