"""Robot and calibration files: presets, round trips, validation messages naming the field."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from calib.errors import RobotFileError
from calib.robot import PRESETS, Calibration, MocapExtrinsic, Robot, load_robot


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
