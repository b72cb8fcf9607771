"""The noise study you can look at: its figure, its place in the report, and the study itself
agreeing with the model a simulated log was drawn from.

The logs are studied at the true calibration (:func:`calib.estimate.problem.prepare_runs` and
the truth's parameters), so that what is tested is the study (residuals and model draws), not
the noise estimation (``test_estimate_variance.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimate import EstimationOptions, NoiseModel
from calib.estimate.noise_study import NoiseStudy, noise_study, wheel_residuals
from calib.estimate.problem import prepare_runs
from calib.html import Figure, Text, read_page
from calib.noise_plots import (
    FIXES_NOTE,
    NOISE_FIGURE,
    VIEW_TESTS,
    noise_items,
    noise_model_of,
    plot_noise_study,
)
from calib.report import write_report
from calib.robot import NoiseRecord, Robot
from sim.kinematic import SlipSettings
from sim.sensors import simulate_run
from sim.trajectories import exciting
from sim.validation import shared_truth

NOMINAL = Robot.nominal_omr4()
#: Planted noise: 2 % slip per 1 ms step and a 0.03 rad/sqrt(s) wheel walk, the simulator's
#: default mocap (0.5 mm / 0.1 deg at 100 Hz).
SLIP, WALK = 0.02, 0.03
PLANTED = NoiseModel(0.5e-3, 0.1, SLIP, wheel_walk=WALK)


def _residuals(n_runs: int, duration_s: float, seed: int) -> tuple[list, list]:
    """Wheel residuals at the true calibration of simulated runs, and the logs."""
    rng = np.random.default_rng(seed)
    truth = shared_truth(NOMINAL, rng)
    logs = []
    for k in range(n_runs):
        motion = exciting(rng, duration_s=duration_s, max_speed_mps=1.0,
                          max_yaw_rate_radps=3.0, max_accel_mps2=3.0)
        logs.append(simulate_run(NOMINAL, truth, motion, duration_s, rng,
                                 slip=SlipSettings(slip_sigma=SLIP, wheel_walk=WALK),
                                 name=f"sim{k}").log)
    runs, layout = prepare_runs(logs, truth, EstimationOptions())
    return wheel_residuals(runs, layout, truth.params("shared"), NOMINAL.beta), logs


@pytest.fixture(scope="module")
def small() -> tuple[NoiseStudy, list]:
    res, logs = _residuals(2, 15.0, seed=3)
    return noise_study(res, PLANTED), logs


def test_figure_has_three_views_per_wheel_and_the_scale_panel(small) -> None:
    study, _ = small
    fig = plot_noise_study(study, NOMINAL.wheel_names)
    axes = fig.axes
    n = NOMINAL.n_wheels
    assert len(axes) == 3 * n + 1
    for j in range(n):
        motion, horizon, acf = axes[3 * j: 3 * j + 3]
        assert NOMINAL.wheel_names[j] in motion.get_ylabel()
        assert "(rad)" in motion.get_ylabel()
        assert horizon.get_xscale() == "log" and horizon.get_yscale() == "log"
        assert "rad^2" in horizon.get_ylabel()
        assert acf.get_xscale() == "linear"
        for ax in (motion, horizon, acf):
            # The data as points, the model as a line, on every view.
            styles = {(ln.get_label(), ln.get_linestyle()) for ln in ax.get_lines()}
            assert ("data", "None") in styles and ("noise model", "-") in styles, styles
    assert axes[3 * n - 3].get_xlabel().endswith("(rad)")
    assert axes[3 * n - 2].get_xlabel() == "horizon (s)"
    assert axes[3 * n - 1].get_xlabel() == "lag (s)"
    scale = axes[-1]
    assert "(%)" in scale.get_ylabel()
    assert [t.get_text() for t in scale.get_xticklabels()] == list(NOMINAL.wheel_names)
    data = next(ln for ln in scale.get_lines() if ln.get_label() == "data")
    np.testing.assert_allclose(data.get_ydata(), 100 * study.run_scale_sd)


def test_report_shows_the_noise_study_first_of_the_plots(small, tmp_path) -> None:
    study, logs = small
    summary = {"format": "omnical-calibration/1", "fit": {}}
    written = write_report(tmp_path, logs, NOMINAL, NOMINAL, summary, [], noise_study=study)
    assert written[0] == tmp_path / NOISE_FIGURE and written[0].stat().st_size > 0
    page = read_page((tmp_path / "index.html").read_text(encoding="utf-8"))
    assert page.images[0] == NOISE_FIGURE
    text = (tmp_path / "index.html").read_text(encoding="utf-8")
    for sentence in VIEW_TESTS:
        assert sentence in text.replace("&#x27;", "'")
    # Pose fixes: a note in its place, no figure.
    other = tmp_path / "fixes"
    write_report(other, logs, NOMINAL, NOMINAL, summary, [], noise_study=FIXES_NOTE)
    assert not (other / NOISE_FIGURE).exists()
    assert FIXES_NOTE in (other / "index.html").read_text(encoding="utf-8")
    assert noise_items(other, FIXES_NOTE) == [Text(FIXES_NOTE)]
    items = noise_items(other, study)
    assert isinstance(items[0], Figure) and len(items) == 1 + len(VIEW_TESTS)


def test_noise_model_of_the_calibration_section() -> None:
    rec = NoiseRecord(0.03, 1.5, 0.2, True, 0.01)
    m = noise_model_of(rec)
    assert (m.slip_sigma, m.sigma_pos_m, m.sigma_yaw_deg, m.wheel_walk) == (0.03, 1.5e-3, 0.2,
                                                                           0.01)
    assert m.slip_tau_s == NoiseModel().slip_tau_s
    assert noise_model_of(NoiseRecord(0.03)).wheel_walk == 0.0  # an older file: no walk
    assert noise_model_of(None) == NoiseModel()


def test_study_agrees_with_the_planted_slip_and_walk() -> None:
    """Three 80 s runs with slip and walk: data over model variance within 0.6-1.6 at every
    horizon with at least 60 sums (both the flat mocap part and the walk's linear rise), the
    lag-1 autocorrelation of both near -1/2, and the std flat against motion for both."""
    res, _ = _residuals(3, 80.0, seed=21)
    study = noise_study(res, PLANTED)
    ratio = study.horizon_ratio()
    windows = 3 * 80.0 / study.window_s
    enough = windows / (study.horizon_s / study.window_s) >= 60
    assert study.horizon_s[enough].max() >= 2.0  # the walk dominates the longest horizons
    assert np.all((ratio[enough] > 0.6) & (ratio[enough] < 1.6)), ratio[enough]
    # The walk shows: the model's long-horizon variance is well above its short-horizon floor.
    assert np.all(study.horizon_var_model[enough][-1] > 3 * study.horizon_var_model[0])
    np.testing.assert_allclose(study.acf[1], study.acf_model[1], atol=0.08)
    ok = np.isfinite(study.motion_std)
    np.testing.assert_allclose(study.motion_std[ok], study.motion_std_model[ok], rtol=0.2)
    # A wrong model is told apart: without the walk the long horizons fall well short.
    wrong = noise_study(res, NoiseModel(0.5e-3, 0.1, SLIP))
    assert np.median(wrong.horizon_ratio()[enough][-1]) > 1.6
