"""Pose fixes with a gyro: the gyro rows of the odometry factors, knots, honesty, the CLI.

Simulated robots on the eight open runs of ``omnical plan --reference fixes`` with start and end
poses only (2 mm / 0.5 deg) and a 200 Hz gyro (0.002 rad/s per sample, 0.005 rad/s bias): with
the gyro the reported standard deviations shrink, and over a batch of robots the errors stay
within them (NEES, coverage); ``graph`` and ``lsq`` agree; the residual's analytic Jacobian
matches finite differences; the simulated gyro's integral is the true heading change.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from calib import kinematics
from calib.cli.main import main
from calib.errors import EstimationError, InputError
from calib.estimate import EstimationOptions, NoiseModel, calibrate, cramer_rao_bound
from calib.estimate.noise import whiten
from calib.estimate.problem import GyroData, Layout, as_fixes, prepare_runs
from calib.estimate.residuals import odometry_terms
from calib.io.csv_io import write_csv_run
from calib.robot import Robot, load_robot
from sim.kinematic import SlipSettings
from sim.plan import PlanNoise, ends_only, open_line_runs
from sim.sensors import GyroSettings, simulate_run
from sim.validation import shared_truth

NOMINAL = Robot.nominal_omr4()
NOISE = PlanNoise()  # fixes at 2 mm / 0.5 deg, 1 % slip
BIAS = 0.005  # rad/s
FIX = EstimationOptions(noise=NoiseModel(NOISE.fix_sigma_pos_m, NOISE.fix_sigma_yaw_deg,
                                         NOISE.slip_sigma), estimate_noise=False)
GYRO = replace(FIX, gyro=True)
NAMES = ("skew_1", "skew_2", "skew_3", "radius", "arm")


def robot_runs(seed: int) -> tuple[Robot, list, list]:
    """A simulated robot, its eight open runs (fixes + gyro) and the simulator's results."""
    rng = np.random.default_rng(seed)
    truth = shared_truth(NOMINAL, rng)
    sensors = replace(NOISE.sensors("fixes", True), gyro=GyroSettings(bias_radps=BIAS))
    sims = [simulate_run(NOMINAL, truth, r.trajectory, r.duration_s, rng, sensors,
                         SlipSettings(slip_sigma=NOISE.slip_sigma), name=r.name)
            for r in open_line_runs(NOMINAL)]
    return truth, [as_fixes(ends_only(s.log)) for s in sims], sims


@pytest.fixture(scope="module")
def scenario():
    return robot_runs(41_000)


# ------------------------------------------------------------------------ the residual
def test_gyro_integral_is_that_of_the_interpolated_rate():
    t = np.array([0.0, 0.1, 0.3, 0.4])
    rate = np.array([1.0, 2.0, 0.0, -1.0])
    g = GyroData.from_samples(t, rate, 0.01)
    # Trapezoids of the piecewise-linear rate; inside a segment the rate is linear.
    assert g.integral(np.array([0.0]), np.array([0.4]))[0] == pytest.approx(0.15 + 0.2 - 0.05)
    assert g.integral(np.array([0.05]), np.array([0.1]))[0] == pytest.approx(0.05 * 1.75)
    assert g.variance_per_s == pytest.approx(0.01**2 * 0.1)
    # Up to 10 sample spacings beyond the samples count, the rate held at the end samples.
    assert g.covers(np.array([0.0, -0.5, -2.0]), np.array([0.4, 1.4, 0.2])).tolist() == [
        True, True, False]
    assert g.integral(np.array([-0.5]), np.array([1.4]))[0] == pytest.approx(0.5 + 0.3 - 1.0)
    with pytest.raises(EstimationError):
        GyroData.from_samples(t[:1], rate[:1], 0.01)


def test_a_gyro_dropout_leaves_its_windows_without_a_gyro_term(scenario):
    """Samples missing for 0.5 s: the windows across the gap get no gyro row (the rate there
    is unknown), the others keep theirs, and the calibration stays within its std."""
    t = np.arange(0.0, 2.0, 0.005)
    keep = (t < 1.0) | (t >= 1.5)
    g = GyroData.from_samples(t[keep], np.ones(keep.sum()), 0.002)
    ta, tb = np.array([0.2, 0.9, 1.2, 1.4, 1.6]), np.array([0.8, 1.1, 1.3, 1.6, 1.9])
    assert g.covers(ta, tb).tolist() == [True, False, False, False, True]
    truth, logs, _ = scenario
    cut = []
    for lg in logs:
        gap = (lg.gyro_t > 1.0) & (lg.gyro_t < 1.5)
        cut.append(replace(lg, gyro_t=lg.gyro_t[~gap], gyro_z=lg.gyro_z[~gap]))
    runs, layout = prepare_runs(cut, NOMINAL, GYRO)
    p = np.zeros(layout.size)
    p[: layout.n_model] = NOMINAL.params(layout.model)
    t_cut = odometry_terms(runs[1], 1, layout, p, runs[1].pose_guess, NOMINAL.beta, GYRO.noise)
    assert 0 < t_cut.n_gyro <= t_cut.e.shape[0] - 2
    # A run whose gyro is missing over all of it between its fixes is used without the gyro.
    gone = replace(logs[0], gyro_t=np.array([0.0, 0.005, 3.865, 3.87]),
                   gyro_z=np.zeros(4))
    runs, layout = prepare_runs([gone, *logs[1:3]], NOMINAL, GYRO)
    assert layout.gyro == (False, True, True) and runs[0].knot_t.size == 0
    res = calibrate(cut, NOMINAL, GYRO, "graph")
    sd = np.sqrt(np.diag(res.solution.covariance))[:5]
    assert np.all(np.abs(res.solution.p[:5] - truth.params("shared")) < 3 * sd)
    assert res.solution.variance_factor < 1.3


def test_info_lists_the_gyro_dropouts(scenario):
    from calib.cli.info import gyro_dropouts

    _, logs, _ = scenario
    lg = logs[1]
    assert gyro_dropouts(lg) == []
    gap = (lg.gyro_t > 1.0) & (lg.gyro_t < 1.5)
    (line,) = gyro_dropouts(replace(lg, gyro_t=lg.gyro_t[~gap], gyro_z=lg.gyro_z[~gap]))
    assert line.startswith("gyro dropout of 0.5 s at 1.000 s: calibrate --gyro leaves")


def test_simulated_gyro_integrates_to_the_true_heading(scenario):
    """With 1 % white slip per 1 ms step, a noise-free gyro's integral over 0.25 s windows
    is the true heading change to well below its own noise (no slip aliased into it)."""
    truth, _, _ = scenario
    r = open_line_runs(NOMINAL)[1]  # a run that turns
    res = simulate_run(NOMINAL, truth, r.trajectory, r.duration_s, np.random.default_rng(5),
                       replace(NOISE.sensors("fixes", True),
                               gyro=GyroSettings(sigma_radps=0.0)),
                       SlipSettings(slip_sigma=NOISE.slip_sigma))
    g = GyroData.from_samples(res.log.gyro_t, res.log.gyro_z, 0.002)
    heading = np.unwrap(res.truth_enc_pose[:, 2])
    k = np.arange(0, res.log.enc_t.size - 26, 25)
    err = (g.integral(res.log.enc_t[k], res.log.enc_t[k + 25])
           - (heading[k + 25] - heading[k]))
    noise = 0.002 * np.sqrt(0.005 * 0.25)  # a real gyro's white noise over one window
    assert np.sqrt(np.mean(err**2)) < 0.2 * noise


def test_gyro_rows_jacobian_matches_finite_differences(scenario):
    _, logs, _ = scenario
    runs, layout = prepare_runs(logs[:2], NOMINAL, GYRO)
    assert layout.names[-4:] == ("gyro_scale_error", "gyro_delay_s", "gyro_bias_1",
                                 "gyro_bias_2")
    run = runs[1]
    assert run.knot_t.size > 0 and run.prior.sum() == 2
    p = np.zeros(layout.size)
    p[: layout.n_model] = NOMINAL.params(layout.model) + 1e-3
    p[layout.gyro_scale_index] = 0.01
    p[layout.gyro_delay_index] = 0.003
    p[layout.gyro_bias_index(1)] = 0.004
    poses = run.pose_guess + 1e-3
    t = odometry_terms(run, 1, layout, p, poses, NOMINAL.beta, GYRO.noise)
    assert t.e.shape[1] == 4 and t.n_gyro == t.e.shape[0]
    h = 1e-7
    for j in range(layout.size):
        dp = np.zeros(layout.size)
        dp[j] = h
        hi = odometry_terms(run, 1, layout, p + dp, poses, NOMINAL.beta, GYRO.noise).e
        lo = odometry_terms(run, 1, layout, p - dp, poses, NOMINAL.beta, GYRO.noise).e
        np.testing.assert_allclose(t.jp[:, 3, j], (hi - lo)[:, 3] / (2 * h), atol=1e-6)
    for i in (0, 1, 2):  # the gyro row against the start and end poses of each window
        dx = np.zeros_like(poses)
        dx[:, i] = h
        hi = odometry_terms(run, 1, layout, p, poses + dx, NOMINAL.beta, GYRO.noise).e[:, 3]
        lo = odometry_terms(run, 1, layout, p, poses - dx, NOMINAL.beta, GYRO.noise).e[:, 3]
        np.testing.assert_allclose(t.ja[:, 3, i] + t.jb[:, 3, i], (hi - lo) / (2 * h),
                                   atol=1e-6)
    # The odometry rows are those without the gyro.
    plain = Layout(layout.model, layout.marker, layout.clock_runs)
    t3 = odometry_terms(run, 1, plain, p[: plain.size], poses, NOMINAL.beta, GYRO.noise)
    np.testing.assert_array_equal(t.e[:, :3], t3.e)
    np.testing.assert_array_equal(t.cov[:, :3, :3], t3.cov)
    assert np.all(t.cov[:, 3, :3] == 0)


def test_gyro_rows_follow_its_noise_at_the_truth(scenario):
    """At the true robot, bias and poses the whitened gyro rows have unit variance."""
    truth, logs, sims = scenario
    runs, layout = prepare_runs(logs, NOMINAL, GYRO)
    sq, n = 0.0, 0
    for k, (run, sim) in enumerate(zip(runs, sims, strict=True)):
        true = sim.truth_enc_pose.copy()
        true[:, 2] = np.unwrap(true[:, 2])
        poses = np.stack([np.interp(run.pose_t, sim.log.enc_t, true[:, j]) for j in range(3)],
                         axis=1)
        p = np.zeros(layout.size)
        p[: layout.n_model] = truth.params(layout.model)
        p[layout.gyro_bias_index(k)] = BIAS
        t = odometry_terms(run, k, layout, p, poses, truth.beta, GYRO.noise)
        r = np.einsum("wab,wb->wa", whiten(t.cov), t.e)[:, 3]
        sq, n = sq + float(np.sum(r**2)), n + t.n_gyro
    lo, hi = stats.chi2.ppf([0.001, 0.999], n) / n
    assert 0.8 < sq / n < 1.2, sq / n
    assert lo - 0.1 < sq / n < hi + 0.1


# ------------------------------------------------------------------------ the estimators
def test_gyro_shrinks_the_std_and_graph_and_lsq_agree(scenario):
    truth, logs, _ = scenario
    plain = calibrate(logs, NOMINAL, FIX, "graph")
    graph = calibrate(logs, NOMINAL, GYRO, "graph")
    lsq = calibrate(logs, NOMINAL, GYRO, "lsq")
    sd_plain = np.sqrt(np.diag(plain.solution.covariance))[:5]
    sd = np.sqrt(np.diag(graph.solution.covariance))
    assert graph.reliable and graph.solution.success and lsq.solution.success
    assert np.all(sd[:5] < 0.97 * sd_plain), sd[:5] / sd_plain
    assert np.all(np.abs(lsq.solution.p - graph.solution.p) < 0.05 * sd)
    err = graph.solution.p[:5] - truth.params("shared")
    assert np.all(np.abs(err) < 3 * sd[:5])
    rec = graph.calibration.fit["gyro"]
    biases = np.array(list(rec["bias_radps"].values()))
    assert len(biases) == 8 and np.all(np.abs(biases - BIAS) < 4 * np.array(
        list(rec["bias_std_radps"].values())))
    assert abs(rec["scale_error"]) < 4 * rec["scale_error_std"]
    assert rec["knot_step_s"] == pytest.approx(GYRO.gyro_step_s, rel=0.2)
    # The bound with the gyro is below the bound without.
    ends = [s.truth_pose[[0, -1]] for s in robot_runs(41_000)[2]]
    b_plain, _ = cramer_rao_bound(logs, truth, FIX, ends)
    b_gyro, names = cramer_rao_bound(logs, truth, GYRO, ends)
    assert names[-1] == "gyro_bias_8"
    assert np.all(np.diag(b_gyro)[:5] < np.diag(b_plain)[:5])


def test_a_late_gyro_is_taken_in(scenario):
    """Gyro stamps 20 ms late on the encoders': the delay is estimated, and the calibration
    is that of the gyro on time to well within its std."""
    _, logs, _ = scenario
    late = [replace(lg, gyro_t=lg.gyro_t + 0.02) for lg in logs]
    on_time = calibrate(logs, NOMINAL, GYRO, "graph")
    res = calibrate(late, NOMINAL, GYRO, "graph")
    rec = res.calibration.fit["gyro"]
    assert abs(rec["delay_s"] - 0.02) < 3 * rec["delay_std_s"] and rec["delay_std_s"] < 2e-3
    sd = np.sqrt(np.diag(on_time.solution.covariance))[:5]
    assert np.all(np.abs(res.solution.p[:5] - on_time.solution.p[:5]) < 0.3 * sd)
    assert res.solution.variance_factor < 1.3


def test_gyro_fixes_stay_honest_over_robots():
    """24 robots: the NEES of the five parameters under the reported covariance is within
    the chi^2 interval, and each 95 % interval covers at least 80 % of the robots."""
    nees, z = [], []
    for seed in range(42_000, 42_024):
        truth, logs, _ = robot_runs(seed)
        res = calibrate(logs, NOMINAL, GYRO, "graph")
        err = res.solution.p[:5] - truth.params("shared")
        cov = res.solution.covariance[:5, :5]
        nees.append(float(err @ np.linalg.solve(cov, err)))
        z.append(err / np.sqrt(np.diag(cov)))
    dof = 5 * len(nees)
    lo, hi = stats.chi2.ppf([0.005, 0.995], dof)
    assert lo < sum(nees) < hi, (sum(nees) / len(nees), lo / len(nees), hi / len(nees))
    cover = np.mean(np.abs(np.array(z)) < 1.96, axis=0)
    assert np.all(cover >= 0.8), dict(zip(NAMES, cover, strict=True))


@pytest.mark.parametrize(("factor", "message"), [
    (-1.0, "turns the other way than the wheels"), (np.degrees(1.0), "degrees per second"),
    (3.0, r"turns 2\.9\dx as far as the wheels \(at most 1\.5x")])
def test_a_gyro_in_other_units_or_flipped_is_named(scenario, factor, message):
    _, logs, _ = scenario
    bad = [replace(lg, gyro_z=lg.gyro_z * factor) for lg in logs]
    with pytest.raises(EstimationError, match=message):
        prepare_runs(bad, NOMINAL, GYRO)
    prepare_runs([replace(lg, gyro_z=lg.gyro_z * 1.05) for lg in logs], NOMINAL, GYRO)


def test_gyro_needs_fixes_and_a_gyro(scenario):
    _, logs, sims = scenario
    with pytest.raises(EstimationError, match="pose fixes only"):
        prepare_runs([sims[0].log], NOMINAL, GYRO)
    bare = [replace(lg, gyro_t=np.zeros(0), gyro_z=np.zeros(0)) for lg in logs]
    with pytest.raises(EstimationError, match="no run has gyro samples"):
        prepare_runs(bare, NOMINAL, GYRO)
    with pytest.raises(EstimationError, match="windowed"):
        calibrate(logs, NOMINAL, GYRO, "windowed")
    # A run without a gyro among runs with one: no bias of its own, no gyro rows.
    runs, layout = prepare_runs([bare[0], *logs[1:3]], NOMINAL, GYRO)
    assert layout.gyro == (False, True, True) and runs[0].knot_t.size == 0
    t = odometry_terms(runs[0], 0, layout, np.r_[NOMINAL.params(layout.model), 0, 0, 0, 0],
                       runs[0].pose_guess, NOMINAL.beta, GYRO.noise)
    assert t.n_gyro == 0 and np.all(t.e[:, 3] == 0) and np.all(t.jp[:, 3] == 0)
    assert kinematics.ParamModel.named("shared", 3).size == layout.n_model


# ------------------------------------------------------------------------ the command line
@pytest.fixture(scope="module")
def gyro_csv(tmp_path_factory, scenario):
    truth, logs, _ = scenario
    root = tmp_path_factory.mktemp("gyro")
    truth.write(root / "truth.yaml")
    paths = []
    for lg in logs:
        write_csv_run(root / lg.name, lg)
        paths.append(str(root / lg.name))
    return root, paths


def test_cli_calibrates_fixes_with_the_gyro(gyro_csv, tmp_path, capsys):
    root, paths = gyro_csv
    out = tmp_path / "cal.yaml"
    code = main(["calibrate", *paths, "--robot", "omr4", "--reference", "fixes", "--model",
                 "shared", "--gyro", "-o", str(out), "--json", "--report", str(tmp_path / "r")])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "gyro of 8 of 8 runs between the fixes" in captured.err
    page = (tmp_path / "r" / "index.html").read_text()
    assert "Gyro (estimated with the calibration)" in page and "Gyro bias per run" in page
    data = json.loads(captured.out)
    assert data["fit"]["estimator"] == "graph"
    assert set(data["fit"]["gyro"]) >= {"scale_error", "bias_radps", "bias_std_radps"}
    truth = load_robot(root / "truth.yaml")
    for w, t in zip(data["wheels"], truth.wheels, strict=True):
        assert abs(w["skew_deg"] - t.skew_deg) < 3 * w["std"]["skew_deg"]
        assert abs(w["arm_m"] - t.arm_m) < 3 * w["std"]["arm_m"]
    code = main(["calibrate", *paths, "--robot", "omr4", "--reference", "fixes", "--model",
                 "shared", "-o", str(tmp_path / "plain.yaml"), "--json"])
    captured = capsys.readouterr()
    assert code == 0 and "carry a gyro; not used unless asked for" in captured.err
    plain = json.loads(captured.out)
    for a, b in zip(data["wheels"], plain["wheels"], strict=True):
        assert a["std"]["skew_deg"] < b["std"]["skew_deg"]


@pytest.mark.parametrize(("extra", "message"), [
    (["--gyro"], "--gyro is used between pose fixes"),
    (["--reference", "fixes", "--gyro-noise", "0.01"], "--gyro-noise is a setting of the gyro"),
    (["--reference", "fixes", "--gyro", "--estimator", "windowed"], "not windowed"),
    (["--reference", "fixes", "--gyro", "--gyro-step", "0"], "--gyro-step"),
])
def test_cli_gyro_errors_are_one_line(gyro_csv, tmp_path, capsys, extra, message):
    _, paths = gyro_csv
    code = main(["calibrate", *paths[:3], "--robot", "omr4", *extra,
                 "-o", str(tmp_path / "c.yaml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1].startswith("omnical: error: ") and message in err[-1], err
    assert not any("Traceback" in line for line in err)
    assert not (tmp_path / "c.yaml").exists()


def test_cli_a_flipped_gyro_is_exit_2(tmp_path, capsys, scenario):
    _, logs, _ = scenario
    paths = []
    for lg in logs[:4]:
        write_csv_run(tmp_path / lg.name, replace(lg, gyro_z=-lg.gyro_z))
        paths.append(str(tmp_path / lg.name))
    code = main(["calibrate", *paths, "--robot", "omr4", "--reference", "fixes", "--gyro",
                 "-o", str(tmp_path / "c.yaml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "mounted upside down" in err[-1], err
    assert err[-1].startswith("omnical: error: ") and not (tmp_path / "c.yaml").exists()


def test_cli_gyro_without_a_gyro_in_the_logs(tmp_path, capsys, scenario):
    _, logs, _ = scenario
    paths = []
    for lg in logs[:3]:
        write_csv_run(tmp_path / lg.name, replace(lg, gyro_t=np.zeros(0), gyro_z=np.zeros(0)))
        paths.append(str(tmp_path / lg.name))
    code = main(["calibrate", *paths, "--robot", "omr4", "--reference", "fixes", "--gyro",
                 "-o", str(tmp_path / "c.yaml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "none of the runs has a gyro" in err[-1], err


def test_gyro_options_are_checked():
    for bad in ({"gyro_step_s": 0.0}, {"gyro_step_s": float("inf")},
                {"noise": NoiseModel(gyro_sigma_radps=0.0)},
                {"noise": NoiseModel(gyro_sigma_radps=float("nan"))}):
        with pytest.raises(InputError):
            EstimationOptions(**bad)


def test_fix_study_outcome_and_summary():
    """sim.fix_study (bench_fixes, pose_fixes.ipynb): one robot's two calibrations, and the
    summary's figures from known outcomes."""
    from sim.fix_study import MODES, FixOutcome, fix_outcome, summarise_fixes

    one = fix_outcome(41_000)
    assert one.reliable == (True, True) and one.error.shape == (2, 5)
    assert np.all(one.std[1] < one.std[0]) and np.all(one.bound[1] < one.bound[0])
    z = np.ones((2, 5))
    a = FixOutcome(1, (True, True), np.array([z[0], 3 * z[1]]), z, z, z)
    b = FixOutcome(2, (True, False), np.array([-z[0], -z[1]]), np.array([z[0], 2 * z[1]]),
                   z, 2 * z)
    s = summarise_fixes([a, b])
    np.testing.assert_allclose(s[MODES[0]]["rmse_over_bound"], 1.0)
    np.testing.assert_allclose(s[MODES[1]]["rmse_over_bound"], np.sqrt(5.0))
    np.testing.assert_allclose(s[MODES[1]]["coverage"], 0.5)
    np.testing.assert_allclose(s[MODES[1]]["inflated"], 0.5)
    assert s[MODES[0]]["reliable"] == 2 and s[MODES[1]]["reliable"] == 1
    np.testing.assert_allclose(s["std_ratio"]["gyro_over_fixes"], np.sqrt(2.5))
    np.testing.assert_allclose(s["std_ratio"]["bound_gyro_over_fixes"], 1.0)


def test_auto_keeps_the_graph_with_a_gyro(scenario):
    """``auto`` turns to windowed when the runs scatter beyond the noise model, but windowed
    cannot use the gyro: with one it stays on graph, whose std carries the inflation."""
    _, logs, _ = scenario
    rng = np.random.default_rng(2)
    moved = []
    for lg in logs:  # end fixes 6 cm off, 30 times their stated noise: runs that disagree
        pose = lg.gt_pose.copy()
        pose[-1, :2] += rng.normal(0.0, 0.06, 2)
        moved.append(replace(lg, gt_pose=pose))
    res = calibrate(moved, NOMINAL, GYRO, "auto")
    sel = res.calibration.fit["estimator_selection"]
    assert sel["graph_std_inflation"] > sel["threshold"]
    assert sel["chosen"] == "graph" and "cannot use the gyro" in sel["why"]
    assert np.max(res.solution.extra["std_inflation"]) == pytest.approx(
        sel["graph_std_inflation"])
    assert calibrate(logs, NOMINAL, GYRO, "auto").calibration.fit[
        "estimator_selection"]["chosen"] == "graph"
