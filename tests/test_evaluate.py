"""calib.evaluate: dead reckoning of a logged run and the error measures, on planted errors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib import se2
from calib.errors import EstimationError
from calib.evaluate import (
    dead_reckon_run,
    marker_track,
    position_errors,
    rpe_rmse,
    summarise,
    track_errors,
)
from calib.robot import MocapExtrinsic, Robot
from calib.runlog import RunLog
from sim import MocapSettings, SensorSettings, draw_truth, rotation, simulate_run


@pytest.fixture(scope="module")
def spin() -> tuple[Robot, RunLog]:
    """Three turns on the spot of a skewed robot, noise-free mocap; returns (truth, log)."""
    rng = np.random.default_rng(11)
    nominal = Robot.nominal_omr4()
    truth = draw_truth(nominal, rng)
    sensors = SensorSettings(mocap=MocapSettings(sigma_pos_m=0.0, sigma_yaw_deg=0.0))
    res = simulate_run(nominal, truth, rotation(turns=3.0), 25.0, rng, sensors)
    return truth.robot, res.log


def test_true_robot_follows_the_truth_through_three_turns(spin: tuple[Robot, RunLog]) -> None:
    truth, log = spin
    t, est, gt = dead_reckon_run(log, truth)
    assert t.shape == (log.gt_t.size,) and est.shape == gt.shape == (t.size, 3)
    np.testing.assert_array_equal(est[0], gt[0])
    # Both headings are continuous: three turns are 6 pi, not wrapped back into (-pi, pi].
    assert gt[-1, 2] - gt[0, 2] == pytest.approx(6 * np.pi, abs=0.05)
    assert np.max(np.abs(np.diff(est[:, 2]))) < 0.1
    np.testing.assert_allclose(est[:, 2], gt[:, 2], atol=1e-3)  # tick quantisation only
    assert np.max(position_errors(est, gt)) < 1e-4
    nominal = track_errors(log.name, *dead_reckon_run(log, Robot.nominal_omr4()))
    assert nominal.final_heading_deg > 100 * np.degrees(abs(est[-1, 2] - gt[-1, 2]))


def test_the_mocap_extrinsic_puts_the_track_on_the_marker(spin: tuple[Robot, RunLog]) -> None:
    # The mocap body 5.8 cm off the wheel centre and turned 2 deg: on the spot it circles the
    # centre, which dead reckoning with the extrinsic follows and without it does not.
    truth, log = spin
    ext = MocapExtrinsic(0.05, -0.03, 2.0, estimated=True)
    marker = marker_track(log.gt_pose, np.array([0.05, -0.03, np.radians(2.0)]))
    moved = replace(log, gt_pose=marker)
    _, est, gt = dead_reckon_run(moved, truth, ext)
    np.testing.assert_allclose(est[0], gt[0], atol=1e-12)
    assert np.max(position_errors(est, gt)) < 1e-4
    np.testing.assert_allclose(est[:, 2], gt[:, 2], atol=1e-3)
    _, est0, gt0 = dead_reckon_run(moved, truth)
    assert np.max(position_errors(est0, gt0)) > 0.1  # about twice the 5.8 cm lever
    # A zero extrinsic is no extrinsic.
    np.testing.assert_array_equal(dead_reckon_run(log, truth, MocapExtrinsic())[1],
                                  dead_reckon_run(log, truth)[1])


def test_planted_offsets_give_their_errors() -> None:
    t = np.linspace(0.0, 10.0, 201)
    truth = np.stack([np.cos(t), np.sin(t), t + np.pi / 2], axis=1)  # unit circle, 10 rad
    est = truth + np.array([0.03, -0.04, np.radians(2.0)])  # 5 cm and 2 deg everywhere
    e = track_errors("planted", t, est, truth)
    assert e.final_position_m == pytest.approx(0.05)
    assert e.max_position_m == pytest.approx(0.05)
    assert e.ape_rmse_m == pytest.approx(0.05)
    assert e.final_heading_deg == pytest.approx(2.0)
    assert e.duration_s == 10.0
    assert e.path_length_m == pytest.approx(10.0, rel=1e-3)  # chords of the unit circle
    # One rigid transform applied to the whole track (a world offset) leaves every relative
    # pose, hence the RPE, unchanged; adding to the heading alone does not.
    assert rpe_rmse(truth + np.array([0.3, 0.2, 0.0]), truth) == pytest.approx(0.0, abs=1e-12)
    turned = se2.compose(np.array([0.0, 0.0, 0.1]), truth)
    assert rpe_rmse(turned, truth) == pytest.approx(0.0, abs=1e-12)
    assert rpe_rmse(est, truth) > 0
    assert np.isnan(rpe_rmse(est[:3], truth[:3], delta=3))


def test_summarise_means_and_maxima() -> None:
    t = np.array([0.0, 1.0])
    truth = np.zeros((2, 3))
    a = track_errors("a", t, truth + np.array([[0, 0, 0], [0.1, 0, 0]]), truth)
    b = track_errors("b", t, truth + np.array([[0, 0, 0], [0, 0.3, np.radians(4.0)]]), truth)
    s = summarise([a, b])
    assert s["runs"] == 2
    assert s["mean_final_position_m"] == pytest.approx(0.2)
    assert s["max_final_position_m"] == pytest.approx(0.3)
    assert s["mean_final_heading_deg"] == pytest.approx(2.0)
    assert s["mean_ape_rmse_m"] == pytest.approx(np.mean([0.1, 0.3]) / np.sqrt(2))


def test_runs_without_usable_ground_truth_raise(spin: tuple[Robot, RunLog]) -> None:
    truth, log = spin
    with pytest.raises(EstimationError, match="no ground truth"):
        dead_reckon_run(replace(log, gt_t=np.zeros(0), gt_pose=np.zeros((0, 3))), truth)
    with pytest.raises(EstimationError, match="do not overlap"):
        dead_reckon_run(replace(log, gt_t=log.gt_t + 100.0), truth)
