"""Robot and calibration files: presets, round trips, validation messages naming the field."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from calib.errors import RobotFileError
from calib.robot import (
    PRESETS,
    Calibration,
    MocapExtrinsic,
    NoiseRecord,
    Robot,
    Wheel,
    check_uncertainty,
    direction_condition,
    load_robot,
    load_yaml,
    noise_level_problem,
)


def test_presets():
    omr4 = Robot.preset("omr4")
    assert omr4.ticks_per_rev == 28_000 and omr4.n_wheels == 3
    np.testing.assert_allclose(omr4.radius, 0.04)
    np.testing.assert_allclose(np.degrees(omr4.beta), [0, 120, 240])
    omni3 = Robot.preset("optiodom-omni3")
    assert omni3.ticks_per_rev == 12 * 1024
    np.testing.assert_allclose(omni3.encoder_sign, -1)
    with pytest.raises(RobotFileError, match="unknown robot preset"):
        Robot.preset("nope")


def test_robot_round_trip(tmp_path):
    robot = Robot.nominal_omr4().with_params("shared", [0.01, -0.02, 0.005, 0.0401, 0.199])
    path = tmp_path / "r.yaml"
    robot.write(path)
    back = load_robot(path)
    assert back == robot
    assert load_robot("omr4") == Robot.nominal_omr4()


def test_derived_ticks_per_rev(tmp_path):
    d = Robot.nominal_omr4().to_dict()
    del d["ticks_per_rev"]
    d.update(encoder_cpr=500, quadrature=4, gear_ratio=14)
    assert Robot.from_dict(d).ticks_per_rev == 28_000


def test_calibration_round_trip(tmp_path):
    robot = Robot.nominal_omr4().with_params("shared", [0.01, -0.02, 0.005, 0.0401, 0.199])
    cov = np.diag([1e-6, 2e-6, 3e-6, 1e-12, 4e-12])
    cal = Calibration(
        robot, "shared",
        std=tuple({"radius_m": 1e-6, "arm_m": 2e-6, "skew_deg": 1e-3} for _ in range(3)),
        covariance_order=("skew_1", "skew_2", "skew_3", "radius", "arm"), covariance=cov,
        mocap_extrinsic=MocapExtrinsic(0.01, 0.0, 0.0, True),
        fit={"estimator": "graph", "runs": np.int64(3), "rms_position_m": np.float64(1e-3)},
    )
    path = tmp_path / "c.yaml"
    cal.write(path)
    text = yaml.safe_load(path.read_text())
    assert text["format"] == "omnical-calibration/1"
    assert all({"radius_m", "arm_m", "skew_deg", "std"} <= set(w) for w in text["wheels"])
    back = Calibration.from_yaml(path)
    assert back.robot == robot
    np.testing.assert_allclose(back.covariance, cov)
    assert back.fit["runs"] == 3 and back.mocap_extrinsic.estimated
    # A calibration file is a robot file too.
    assert load_robot(path) == robot


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(format="bogus/1"), "field 'format'"),
        (lambda d: d.pop("ticks_per_rev"), "ticks_per_rev"),
        (lambda d: d.update(ticks_per_rev=-3), "must be positive"),
        (lambda d: d["wheels"].pop(), "at least 3 wheels"),
        (lambda d: d["wheels"][1].pop("radius_m"), r"wheels\[1\]: missing field 'radius_m'"),
        (lambda d: d["wheels"][0].update(radius_m="big"), "'radius_m' must be a number"),
        (lambda d: d["wheels"][2].update(arm_m=float("nan")), "'arm_m' must be finite"),
        (lambda d: d["wheels"][0].update(encoder_sign=2), "'encoder_sign' must be 1 or -1"),
        (lambda d: d["wheels"][1].update(name="wheel_1"), "names must be unique"),
        (lambda d: d["wheels"][0].update(radius_m=0.0), "must be positive"),
        (lambda d: d.update(topics={"odom": "/x"}), "unknown topics"),
        (lambda d: [w.update(beta_deg=0.0) for w in d["wheels"]], "degenerate"),
    ],
)
def test_validation_names_the_field(tmp_path, mutate, message):
    d = Robot.nominal_omr4().to_dict()
    mutate(d)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(RobotFileError, match=message):
        load_robot(path)


def test_unreadable_files(tmp_path):
    with pytest.raises(RobotFileError, match="no such robot file"):
        load_robot(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("format: [unclosed\n")
    with pytest.raises(RobotFileError, match="not valid YAML"):
        load_robot(bad)
    bad.write_text("- just a list\n")
    with pytest.raises(RobotFileError, match="expected a YAML mapping"):
        load_robot(bad)


def test_params_round_trip_per_wheel():
    robot = Robot.nominal_omr4()
    p = np.array([0.01, 0.02, -0.01, 0.039, 0.04, 0.041, 0.2, 0.201, 0.199])
    np.testing.assert_allclose(robot.with_params("per-wheel", p).params("per-wheel"), p)


def test_every_preset_name_loads():
    assert [load_robot(name).name for name in PRESETS] == list(PRESETS)


def test_fit_record_with_numpy_values_nan_and_paths_round_trips(tmp_path):
    cal = Calibration(
        Robot.nominal_omr4(), "shared",
        fit={"std_inflation": {"skew_1": np.float32(1.5)}, "outliers": np.array([3, 7]),
             "clock_offsets_s": (np.float64(0.01), float("nan")), "log": tmp_path / "run.mcap",
             "converged": np.bool_(True)},
    )
    d = cal.to_dict()
    assert d["fit"]["outliers"] == [3, 7] and type(d["fit"]["outliers"][0]) is int
    assert d["fit"]["log"] == str(tmp_path / "run.mcap") and d["fit"]["converged"] is True
    path = tmp_path / "c.yaml"
    cal.write(path)
    back = Calibration.from_yaml(path).fit
    assert back["std_inflation"] == {"skew_1": 1.5} and back["outliers"] == [3, 7]
    assert back["clock_offsets_s"][0] == 0.01 and np.isnan(back["clock_offsets_s"][1])
    with pytest.raises(TypeError, match="not JSON serialisable"):
        Calibration(Robot.nominal_omr4(), "shared", fit={"bad": {1, 2}}).to_dict()


# ---------------------------------------------------------------- the stricter reader
def test_degeneracy_does_not_depend_on_scale(tmp_path):
    base = Robot.nominal_omr4()
    for r, arm in ((400.0, 999.0), (2e-6, 5e-6), (0.04, 0.2)):
        scaled = base.with_params("shared", [0.0, 0.0, 0.0, r, arm])
        path = tmp_path / "r.yaml"
        scaled.write(path)
        assert load_robot(path).radius[0] == r
        assert direction_condition(scaled) == pytest.approx(direction_condition(base))
    assert direction_condition(base) < 10
    d = base.to_dict()
    d["wheels"][1]["beta_deg"] = 360.0  # parallel to wheel 1
    with pytest.raises(RobotFileError, match="degenerate"):
        Robot.from_dict(d)


def test_yaml_numbers_duplicates_and_expansion(tmp_path):
    path = tmp_path / "n.yaml"
    path.write_text("a: 4e-2\nb: 2.8E4\nc: 28000\nd: -1.5e+3\ne: 1_000\nf: 1e5x\n")
    assert load_yaml(path) == {"a": 0.04, "b": 28000.0, "c": 28000, "d": -1500.0, "e": 1000,
                               "f": "1e5x"}
    assert type(load_yaml(path)["c"]) is int
    path.write_text("a: 1\nb: 2\na: 3\n")
    with pytest.raises(RobotFileError, match=r"line 3 \(duplicate key 'a'\)"):
        load_yaml(path)
    path.write_text("base: &b {x: 1}\nmerged: {<<: *b, x: 2}\n")  # merge keys may override
    assert load_yaml(path)["merged"] == {"x": 2}
    path.write_text("a: &a [1, 2]\nb: [*a, *a, *a]\n")  # shared nodes are fine
    assert load_yaml(path)["b"] == [[1, 2]] * 3
    path.write_text("a: &a [x]\n" + "".join(
        f"{k}: &{k} [{', '.join([f'*{p}'] * 20)}]\n" for p, k in zip("abcd", "bcde", strict=True)))
    with pytest.raises(RobotFileError, match="expands to more than"):
        load_yaml(path)
    path.write_bytes(b"\xef\xbb\xbfformat: x\n")
    assert load_yaml(path) == {"format": "x"}
    path.write_bytes(b"format: \xff\n")
    with pytest.raises(RobotFileError, match="not UTF-8 text"):
        load_yaml(path)


def test_noise_record_round_trip(tmp_path):
    cal = Calibration(Robot.nominal_omr4(), noise=NoiseRecord(0.01, 0.5, None, True))
    path = tmp_path / "c.yaml"
    cal.write(path)
    back = Calibration.from_yaml(path)
    assert back.noise == NoiseRecord(0.01, 0.5, None, True)
    assert "mocap_sigma_deg" not in yaml.safe_load(path.read_text())["noise"]


def _reads_or_refuses(tmp_path, d: dict, message: str | None):
    """Write ``d`` as c.yaml; it must read (``message`` None) or be refused matching it."""
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(d))
    if message is None:
        Calibration.from_yaml(path)
    else:
        with pytest.raises(RobotFileError, match=message):
            Calibration.from_yaml(path)
    return path


@pytest.mark.parametrize(("edit", "message"), [
    (lambda d: d["wheels"][0].update(skew=1.0), r"wheels\[0\]: unknown field 'skew'; did you "
                                                r"mean 'skew_deg'\?"),
    (lambda d: d.update(tick_per_rev=1), r"unknown field 'tick_per_rev'; did you mean "
                                         r"'ticks_per_rev'\?"),
    (lambda d: d.update(colour="red"), r"unknown field 'colour'; expected one of format"),
    (lambda d: d["wheels"][0].update(encoder_sign=True), "'encoder_sign' must be 1 or -1"),
    (lambda d: d["wheels"][0].update(encoder_sign=-1.0), None),
    (lambda d: d.update(fit=5), "field 'fit' must be a mapping"),
    (lambda d: d.update(fit=None), None),
    (lambda d: d.update(covariance={"order": ["a", "b"], "matrix": [[1, 2], [3, 1]]}),
     "must be symmetric"),
    (lambda d: d.update(covariance={"order": ["a"], "matrix": [[True]]}), "numbers only"),
    (lambda d: d.update(covariance={"order": ["a"], "matrix": [[-1.0]]}), "negative variance"),
    (lambda d: d.update(covariance={"order": ["a", "a"], "matrix": [[1, 0], [0, 1]]}),
     "names a parameter twice"),
    (lambda d: d.update(mocap_extrinsic={"x_m": 1e400}), "'x_m' must be finite"),
    (lambda d: d.update(model=["shared"]), "field 'model' must be one of"),
    (lambda d: d.update(name={"a": 1}), "field 'name' must be a string"),
    (lambda d: d["wheels"][1].update(std={"radius_m": -1.0}), "must not be negative"),
    (lambda d: d.update(topics={"pose": 5}), r"topics\.pose must be a topic name"),
    (lambda d: d.update(noise={"slip": -0.1}), r"'noise\.slip' must be a non-negative number"),
    (lambda d: d["wheels"][0].update(radius_m=1e-300), r"'radius_m' must be between 1e-06 and "
                                                       r"1000 m, got 1e-300"),
    (lambda d: d["wheels"][2].update(arm_m=1e308), r"'arm_m' must be between"),
    (lambda d: d.update(ticks_per_rev=0.5), r"'ticks_per_rev' must be between 1 and 1e\+12"),
    (lambda d: d["wheels"][0].update(beta_deg=1e9), r"'beta_deg' must be within \+-360"),
    (lambda d: d.update(mocap_extrinsic={"x_m": 1e300}), r"'x_m' must be within \+-1000"),
    (lambda d: d.update(noise={"slip": 1e300}), r"'noise\.slip' must be at most 10"),
    (lambda d: d.update(covariance={"order": [], "matrix": []}), None),
])
def test_every_level_of_the_schema_is_checked(tmp_path, edit, message):
    d = Robot.nominal_omr4().to_dict()
    edit(d)
    path = _reads_or_refuses(tmp_path, d, message)
    if message is not None:
        with pytest.raises(RobotFileError, match=message):
            load_robot(path)  # a robot file is validated whole too


# ---------------------------------------------------------------------- uncertainty bounds
def _shared_with_covariance(scale: float) -> dict:
    """A shared-model calibration whose covariance (skews 0.02 deg, radius 5.7 um, arm 30 um
    sd) is multiplied by ``scale``."""
    cal = Calibration(Robot.nominal_omr4(), "shared",
                      covariance_order=("skew_1", "skew_2", "skew_3", "radius", "arm"),
                      covariance=np.diag([4e-4, 4e-4, 4e-4, 5.7e-6**2, 3e-5**2]) * scale)
    return cal.to_dict()


@pytest.mark.parametrize(("scale", "message"), [
    (1.0, None),
    (1e6, None),  # radius sd 5.7 mm on a 40 mm wheel: poor, not absurd
    # issue 18 item 3: radius sd 57 mm on a 40 mm wheel (and skews sd 200 deg)
    (1e8, r"c\.yaml: covariance entry 'skew_1' has a standard deviation of 200 deg, more than "
          r"the 45 deg a calibrated skew may have"),
    (1e300, r"covariance entry 'skew_1' has a standard deviation of 2e\+148 deg"),
])
def test_a_covariance_larger_than_the_values_is_refused_naming_the_entry(tmp_path, scale,
                                                                         message):
    _reads_or_refuses(tmp_path, _shared_with_covariance(scale), message)


@pytest.mark.parametrize(("name", "variance", "message"), [
    ("radius", 0.04**2, None),  # a std equal to the value is the limit, accepted
    ("radius", 0.057**2, r"covariance entry 'radius' has a standard deviation of 0\.057 m, "
                         r"more than the radius itself \(0\.04 m\)"),
    ("arm", 0.25**2, r"covariance entry 'arm' has a standard deviation of 0\.25 m, more than "
                     r"the arm itself \(0\.2 m\)"),
    ("skew_3", 45.0**2, None),
    ("skew_3", 46.0**2, r"covariance entry 'skew_3' has a standard deviation of 46 deg"),
])
def test_each_covariance_entry_is_held_to_its_value(tmp_path, name, variance, message):
    d = _shared_with_covariance(1.0)
    order = d["covariance"]["order"]
    d["covariance"]["matrix"][order.index(name)][order.index(name)] = variance
    _reads_or_refuses(tmp_path, d, message)


def test_per_wheel_covariance_entries_are_held_to_their_own_wheel(tmp_path):
    robot = Robot.nominal_omr4()
    wheels = tuple(w if i != 1 else Wheel(w.name, w.beta_deg, 1, 0.02, 0.2) for i, w in
                   enumerate(robot.wheels))
    names = tuple(f"{k}_{i}" for k in ("skew", "radius", "arm") for i in (1, 2, 3))
    var = np.full(9, 1e-8)
    var[names.index("radius_1")] = 0.03**2  # below wheel 1's 40 mm
    cal = Calibration(Robot("r", 28000, wheels), "per-wheel", covariance_order=names,
                      covariance=np.diag(var))
    path = tmp_path / "c.yaml"
    cal.write(path)
    Calibration.from_yaml(path)
    var[names.index("radius_2")] = 0.03**2  # above wheel 2's 20 mm
    Calibration(cal.robot, "per-wheel", covariance_order=names,
                covariance=np.diag(var)).write(path)
    with pytest.raises(RobotFileError, match=r"'radius_2' has a standard deviation of 0\.03 m, "
                                             r"more than the radius itself \(0\.02 m\)"):
        Calibration.from_yaml(path)


@pytest.mark.parametrize(("std", "message"), [
    ({"radius_m": 0.04, "arm_m": 0.2, "skew_deg": 45.0}, None),
    ({"radius_m": 0.057}, r"wheels\[1\]\.std: field 'radius_m' is 0\.057 m, more than the "
                          r"radius itself \(0\.04 m\)"),
    ({"arm_m": 0.3}, r"wheels\[1\]\.std: field 'arm_m' is 0\.3 m, more than the arm itself"),
    ({"skew_deg": 90.0}, r"wheels\[1\]\.std: field 'skew_deg' is 90 deg, more than the 45 deg"),
])
def test_a_std_larger_than_its_value_is_refused_naming_the_wheel(tmp_path, std, message):
    d = Robot.nominal_omr4().to_dict()
    for w in d["wheels"]:
        w["std"] = {"radius_m": 1e-5, "arm_m": 1e-4, "skew_deg": 0.01}
    d["wheels"][1]["std"].update(std)
    _reads_or_refuses(tmp_path, d, message)


def test_check_uncertainty_refuses_what_code_builds_too():
    """A Calibration built in code (no file) meets the same rule, NaN and inf included."""
    robot = Robot.nominal_omr4()
    order = ("skew_1", "skew_2", "skew_3", "radius", "arm")
    for bad in (np.inf, np.nan, 0.05**2):
        cov = np.diag([1e-4, 1e-4, 1e-4, bad, 1e-8])
        with pytest.raises(RobotFileError, match="covariance entry 'radius'"):
            check_uncertainty(Calibration(robot, covariance_order=order, covariance=cov))
    check_uncertainty(Calibration(robot, covariance_order=order,
                                  covariance=np.diag([1e-4, 1e-4, 1e-4, 1e-10, 1e-8])))


@pytest.mark.parametrize(("key", "value", "problem"), [
    ("slip", 0.0, None), ("slip", 10.0, None), ("slip", 10.000001, "must be at most 10"),
    ("slip", 1e6, "must be at most 10"), ("slip", -1e-9, "must be a non-negative number"),
    ("slip", float("nan"), "must be a non-negative number"), ("slip", "0.1", "non-negative"),
    ("slip", True, "non-negative"), ("slip", 10**400, "non-negative"),
    ("mocap_sigma_mm", 1e4, None), ("mocap_sigma_mm", 1.1e4, "must be at most 10000"),
    ("mocap_sigma_deg", 360, None), ("mocap_sigma_deg", 361, "must be at most 360"),
])
def test_one_rule_for_a_noise_level(key, value, problem):
    got = noise_level_problem(key, value)
    assert (got is None) if problem is None else (got is not None and problem in got)
