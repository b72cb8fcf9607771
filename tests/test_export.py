"""``omnical export --to omni-wheel-drive-controller``: the exported file against the controller.

The controller's odometry is re-implemented here from its C++ source (ros-controls/
ros2_controllers, ``omni_wheel_drive_controller/src/odometry.cpp``), checked against that
package's own unit tests (``test/test_odometry.cpp``), and then run on the exported parameters
with the joint signs a real stack would report.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

import calib.cli.main as cli_main
from calib import kinematics, se2
from calib.errors import InputError, RobotFileError
from calib.export import (
    UNUSED_VARIANCE,
    ExportOptions,
    controller_robot,
    controller_twist,
    export,
    fit_omni_wheel_drive,
    motion_from_run,
    reference_motion,
)
from calib.io import read_logs
from calib.robot import Calibration, Robot, Wheel

TARGET = "omni-wheel-drive-controller"


# ------------------------------------------------------------------ the controller, in Python
class RosOmniOdometry:
    """A line-by-line transcription of ``omni_wheel_drive_controller::Odometry``.

    ``setParams(robot_radius, wheel_radius, wheel_offset, wheel_count)`` is the constructor;
    ``update_from_pos``, ``update_from_vel``, ``compute_robot_velocity`` and ``integrate`` follow
    the C++ methods of the same names, including the 1e-6 thresholds.
    """

    def __init__(self, robot_radius: float, wheel_radius: float, wheel_offset: float,
                 wheel_count: int) -> None:
        self.robot_radius = robot_radius
        self.wheel_radius = wheel_radius
        self.wheel_offset = wheel_offset
        self.old_pos = np.zeros(wheel_count)
        self.x = self.y = self.heading = 0.0
        self.vx = self.vy = self.omega = 0.0

    def compute_robot_velocity(self, wheels_vel: np.ndarray) -> np.ndarray:
        n = len(wheels_vel)
        angle_bw_wheels = 2.0 * math.pi / n
        a = np.empty((n, 3))
        for i in range(n):
            theta = angle_bw_wheels * i + self.wheel_offset
            a[i] = (math.sin(theta), -math.cos(theta), -self.robot_radius)
        # Eigen's bdcSvd().solve() is the minimum-norm least-squares solution.
        return np.linalg.lstsq(a, np.asarray(wheels_vel) * self.wheel_radius, rcond=None)[0]

    def update_from_pos(self, wheels_pos: np.ndarray, dt: float) -> bool:
        if abs(dt) < 1e-6 or len(wheels_pos) != len(self.old_pos):
            return False
        vel = (np.asarray(wheels_pos, dtype=float) - self.old_pos) / dt
        self.old_pos = np.asarray(wheels_pos, dtype=float).copy()
        return self.update_from_vel(vel, dt)

    def update_from_vel(self, wheels_vel: np.ndarray, dt: float) -> bool:
        if abs(dt) < 1e-6 or len(wheels_vel) != len(self.old_pos):
            return False
        v = self.compute_robot_velocity(wheels_vel)
        self.integrate(v[0], v[1], v[2], dt)
        self.vx, self.vy, self.omega = v
        return True

    def integrate(self, vx: float, vy: float, omega: float, dt: float) -> None:
        if abs(dt) < 1e-6:
            return
        dx, dy, dh = vx * dt, vy * dt, omega * dt
        if abs(dh) < 1e-6:
            self.x += dx * math.cos(self.heading) - dy * math.sin(self.heading)
            self.y += dx * math.sin(self.heading) + dy * math.cos(self.heading)
            self.heading += dh
        else:
            old = self.heading
            self.heading += dh
            self.x += (dx / dh) * (math.sin(self.heading) - math.sin(old)) + (dy / dh) * (
                math.cos(self.heading) - math.cos(old))
            self.y += -(dx / dh) * (math.cos(self.heading) - math.cos(old)) + (dy / dh) * (
                math.sin(self.heading) - math.sin(old))


def test_transcription_reproduces_the_packages_own_tests():
    """test/test_odometry.cpp: four wheels, R = 1 m, r = 0.1 m, offset 0, dt = 1 s."""
    cases = [([0.0, 10.0, 0.0, -10.0], (1.0, 0.0, 0.0)),
             ([-10.0, 0.0, 10.0, 0.0], (0.0, 1.0, 0.0)),
             ([-20.0, -20.0, -20.0, -20.0], (0.0, 0.0, 2.0))]
    for vel, pose in cases:
        odo = RosOmniOdometry(1.0, 0.1, 0.0, 4)
        assert odo.update_from_vel(np.array(vel), 1.0)
        assert (odo.x, odo.y, odo.heading) == pytest.approx(pose, abs=1e-5)
    odo = RosOmniOdometry(1.0, 0.1, 0.0, 4)
    assert odo.update_from_vel(np.array([-15.0, 5.0, -5.0, -25.0]), 1.0)  # TestCurvedMotion
    assert odo.x == pytest.approx(1.5 * math.sin(1.0) + 0.5 * (math.cos(1.0) - 1.0), abs=1e-5)
    assert odo.y == pytest.approx(-1.5 * (math.cos(1.0) - 1.0) + 0.5 * math.sin(1.0), abs=1e-5)
    assert not RosOmniOdometry(1.0, 0.1, 0.0, 4).update_from_vel(np.ones(4), 1e-7)
    odo = RosOmniOdometry(1.0, 0.1, 0.0, 4)
    assert odo.update_from_pos(np.array([0.0, 10.0, 0.0, -10.0]), 1.0)  # TestUpdateFromPosition
    assert (odo.x, odo.vx) == pytest.approx((1.0, 1.0), abs=1e-5)


def test_library_forward_model_is_the_transcription(rng):
    for _ in range(20):
        offset, big_r, r = rng.uniform(-np.pi, np.pi), rng.uniform(0.1, 0.5), rng.uniform(0.02, 0.1)
        u = rng.normal(size=3) * 10
        odo = RosOmniOdometry(big_r, r, offset, 3)
        np.testing.assert_allclose(controller_twist(offset, big_r, r, u),
                                   odo.compute_robot_velocity(u), rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------ helpers
def _cw_mixed_robot() -> Robot:
    """Wheels listed clockwise, mixed encoder signs: the export must reorder and flip some."""
    wheels = (Wheel("front", 90.0, 1, 0.03, 0.15), Wheel("rear_right", 330.0, -1, 0.03, 0.15),
              Wheel("rear_left", 210.0, 1, 0.03, 0.15))
    return Robot("mixed", 4096.0, wheels)


def _skewed(robot: Robot, skew_deg, radius_m=None, arm_m=None) -> Robot:
    wheels = tuple(
        replace(w, skew_deg=float(s),
                radius_m=float(radius_m[i]) if radius_m is not None else w.radius_m,
                arm_m=float(arm_m[i]) if arm_m is not None else w.arm_m)
        for i, (w, s) in enumerate(zip(robot.wheels, skew_deg, strict=True)))
    return replace(robot, wheels=wheels)


def _std(n: int, skew_deg=0.02, radius_m=1e-5, arm_m=2e-4):
    return tuple({"radius_m": radius_m, "arm_m": arm_m, "skew_deg": skew_deg} for _ in range(n))


def _run_export(calib_path: Path, out: Path, *extra: str, capsys=None) -> dict:
    code = cli_main.main(["export", str(calib_path), "--to", TARGET, "-o", str(out), "--json",
                          *extra])
    assert code == 0
    assert capsys is not None
    return json.loads(capsys.readouterr().out)


def _controller_track(params: dict, joint_pos: np.ndarray, dt: float) -> np.ndarray:
    """Poses of the re-implemented controller fed cumulative joint positions (N + 1, n)."""
    odo = RosOmniOdometry(params["robot_radius"], params["wheel_radius"], params["wheel_offset"],
                          len(params["wheel_names"]))
    out = [(0.0, 0.0, 0.0)]
    odo.update_from_pos(joint_pos[0], dt)  # the first reading (all zero) only sets the origin
    for p in joint_pos[1:]:
        assert odo.update_from_pos(p, dt)
        out.append((odo.x, odo.y, odo.heading))
    return np.array(out)


def _joint_positions(robot: Robot, doc: dict, angles: np.ndarray) -> np.ndarray:
    """What the hardware reports to the controller after the exported joint reversals.

    ``angles`` are our wheel angles (N, n) in calibration order; a joint reports them times its
    encoder sign (the counter's direction, as in omnical's JointState logs), negated where the
    export says the joint must be reversed, in the order of the file's ``wheel_names``.
    """
    params = doc["parameters"]["omni_wheel_drive_controller"]["ros__parameters"]
    reported = angles * robot.encoder_sign
    flip = np.array([-1.0 if w.name in doc["reversed_joints"] else 1.0 for w in robot.wheels])
    idx = [robot.wheel_names.index(name) for name in params["wheel_names"]]
    return (reported * flip)[:, idx]


# ------------------------------------------------------------------ exact cases
@pytest.mark.parametrize(("robot", "reversed_joints"), [
    (Robot.nominal_omr4(), ["wheel_1", "wheel_2", "wheel_3"]),
    (Robot.optiodom_omni3(), []),
    (_cw_mixed_robot(), ["front", "rear_left"]),
], ids=["omr4", "optiodom-omni3", "clockwise-mixed-signs"])
def test_exported_file_drives_the_controller_exactly(robot, reversed_joints, tmp_path, capsys,
                                                     rng):
    """Zero skew, one radius, one arm: the controller's odometry equals ours to 1e-9."""
    cal_path = tmp_path / "cal.yaml"
    Calibration(robot, "shared", std=_std(3)).write(cal_path)
    out = tmp_path / "params.yaml"
    doc = _run_export(cal_path, out, capsys=capsys)
    params = yaml.safe_load(out.read_text())["omni_wheel_drive_controller"]["ros__parameters"]
    assert params == doc["parameters"]["omni_wheel_drive_controller"]["ros__parameters"]
    assert sorted(doc["reversed_joints"]) == sorted(reversed_joints)
    assert set(params) == {"type", "wheel_names", "wheel_offset", "robot_radius", "wheel_radius",
                           "diagonal_covariance"}
    assert params["type"] == "omni_wheel_drive_controller/OmniWheelDriveController"
    assert all(isinstance(params[k], float) for k in ("wheel_offset", "robot_radius",
                                                      "wheel_radius"))

    f_cal = kinematics.forward_matrix(robot.wheel_matrix())
    # Random wheel speeds, one per 10 ms update, held for the update.
    dt = 0.01
    rates = rng.normal(scale=8.0, size=(400, 3))
    angles = np.vstack([np.zeros((1, 3)), np.cumsum(rates * dt, axis=0)])
    joints = _joint_positions(robot, doc, angles)
    odo = RosOmniOdometry(params["robot_radius"], params["wheel_radius"], params["wheel_offset"],
                          3)
    for k in range(rates.shape[0]):
        assert odo.update_from_pos(joints[k + 1], dt)
        np.testing.assert_allclose((odo.vx, odo.vy, odo.omega), f_cal @ rates[k], rtol=0,
                                   atol=1e-9)
    track = _controller_track(params, joints, dt)
    ours = se2.integrate(np.zeros(3), (rates * dt) @ f_cal.T)
    heading = np.concatenate([[0.0], np.cumsum((rates * dt) @ f_cal[2])])
    np.testing.assert_allclose(track[:, :2], ours[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(track[:, 2], heading, rtol=0, atol=1e-9)
    assert doc["leftover"]["summary"]["max_final_position_m"] < 1e-9


def test_unreversed_joints_would_drive_it_wrong(tmp_path, capsys, rng):
    """The reversals are needed: without them the controller's twist is the opposite."""
    robot = Robot.nominal_omr4()
    cal_path = tmp_path / "cal.yaml"
    Calibration(robot).write(cal_path)
    doc = _run_export(cal_path, tmp_path / "p.yaml", capsys=capsys)
    params = doc["parameters"]["omni_wheel_drive_controller"]["ros__parameters"]
    rates = rng.normal(size=3)
    odo = RosOmniOdometry(params["robot_radius"], params["wheel_radius"], params["wheel_offset"],
                          3)
    raw = rates * robot.encoder_sign  # as the counters report them, no reversal
    np.testing.assert_allclose(odo.compute_robot_velocity(raw),
                               -kinematics.forward_matrix(robot.wheel_matrix()) @ rates,
                               atol=1e-12)


def test_equal_skews_are_absorbed_by_the_wheel_offset():
    """A common skew alpha is a rotation: offset - alpha, robot_radius = L cos(alpha), exact."""
    alpha = 1.7
    robot = _skewed(Robot.nominal_omr4(), [alpha] * 3)
    fit = export(Calibration(robot, "shared", std=_std(3)), TARGET)
    assert fit.params.wheel_offset_rad == pytest.approx(-math.pi / 2 - math.radians(alpha),
                                                        abs=1e-12)
    assert fit.params.robot_radius_m == pytest.approx(0.2 * math.cos(math.radians(alpha)),
                                                      rel=1e-12)
    assert fit.params.wheel_radius_m == pytest.approx(0.04, rel=1e-12)
    assert fit.leftover_summary["max_final_position_m"] < 1e-9
    assert max(abs(d["direction_residual_deg"]) for d in fit.dropped) < 1e-9


# ------------------------------------------------------------------ what it cannot express
def test_skewed_calibration_reports_a_leftover():
    skews = [1.0, -0.5, 0.8]
    robot = _skewed(Robot.nominal_omr4(), skews, radius_m=[0.04, 0.0401, 0.0399],
                    arm_m=[0.2, 0.201, 0.199])
    fit = export(Calibration(robot, "per-wheel", std=_std(3)), TARGET)
    s = fit.leftover_summary
    assert s["mean_final_position_m"] > 0.01  # 14 reference motions of 10 s at 0.5 m/s
    assert s["mean_final_heading_deg"] > 0.5
    assert fit.rms_velocity_error_m_s > 1e-3
    # The mean skew goes into the offset; the differences are dropped.
    mean = float(np.mean(skews))
    for d, s_i in zip(fit.dropped, skews, strict=True):
        assert d["skew_deg"] == s_i
        assert d["direction_residual_deg"] == pytest.approx(-(s_i - mean), abs=0.05)
    assert fit.params.wheel_offset_rad == pytest.approx(-math.pi / 2 - math.radians(mean),
                                                        abs=math.radians(0.05))


def test_reported_leftover_is_what_the_controller_does(optiodom_dir, rng):
    """On a real run, the leftover is the re-implemented controller against our odometry."""
    robot = _skewed(Robot.optiodom_omni3(), [0.4, 0.2, 1.2], radius_m=[0.0490, 0.0491, 0.0492],
                    arm_m=[0.19, 0.20, 0.185])
    cal = Calibration(robot, "per-wheel", std=_std(3))
    runs = read_logs([optiodom_dir / "square" / "221220201934"], robot)[:2]
    fit = export(cal, TARGET, runs)
    assert fit.motion_source == "logs"
    p = fit.params
    params = {"robot_radius": p.robot_radius_m, "wheel_radius": p.wheel_radius_m,
              "wheel_offset": p.wheel_offset_rad, "wheel_names": list(p.wheel_names)}
    doc = {"parameters": {"omni_wheel_drive_controller": {"ros__parameters": params}},
           "reversed_joints": list(fit.reversed_joints)}
    f_cal = kinematics.forward_matrix(robot.wheel_matrix())
    for run, left in zip(runs, fit.leftover, strict=True):
        motion = motion_from_run(run, robot, 100.0)
        angles = np.vstack([np.zeros((1, 3)), np.cumsum(motion.increments, axis=0)])
        track = _controller_track(params, _joint_positions(robot, doc, angles), motion.dt_s)
        ours = se2.integrate(np.zeros(3), motion.increments @ f_cal.T)
        final = float(np.hypot(*(track[-1, :2] - ours[-1, :2])))
        assert left["final_position_m"] == pytest.approx(final, rel=1e-6, abs=1e-9)
        assert left["final_position_m"] > 1e-3
        heading = float(np.sum(motion.increments @ f_cal[2]))
        assert left["final_heading_deg"] == pytest.approx(
            abs(math.degrees(track[-1, 2] - heading)), rel=1e-6, abs=1e-9)


def test_controller_robot_reads_logs_like_the_controller(rng):
    robot = _skewed(Robot.optiodom_omni3(), [0.4, -0.3, 1.0])
    fit = export(Calibration(robot), TARGET)
    p = fit.params
    twin = controller_robot(robot, p.wheel_offset_rad, p.robot_radius_m, p.wheel_radius_m,
                            fit.mapping)
    rates = rng.normal(size=(50, 3))
    joint = fit.mapping.to_controller(rates)
    np.testing.assert_allclose(kinematics.forward_kinematics(twin.wheel_matrix(), rates),
                               controller_twist(p.wheel_offset_rad, p.robot_radius_m,
                                                p.wheel_radius_m, joint), atol=1e-12)


# ------------------------------------------------------------------ covariances
def test_covariances_are_positive_and_follow_the_calibration():
    robot = _skewed(Robot.nominal_omr4(), [0.5, -0.2, 0.3])
    small = export(Calibration(robot, "per-wheel", std=_std(3)), TARGET)
    large = export(Calibration(robot, "per-wheel", std=_std(3, 0.04, 2e-5, 4e-4)), TARGET)
    for fit in (small, large):
        for v in (fit.params.pose_variance, fit.params.twist_variance):
            assert len(v) == 6 and all(math.isfinite(x) and x > 0 for x in v)
            assert v[2] == v[3] == v[4] == UNUSED_VARIANCE
    for kind in ("pose", "twist"):
        ps, pl = (np.array(f.covariance_parts[kind]["parameters"]) for f in (small, large))
        np.testing.assert_allclose(pl, 4.0 * ps, rtol=1e-3)  # every std doubled
        np.testing.assert_array_equal(small.covariance_parts[kind]["model"],
                                      large.covariance_parts[kind]["model"])


def test_slip_enters_the_covariance():
    robot = Robot.nominal_omr4()
    cal = Calibration(robot, std=_std(3))
    dry = export(cal, TARGET)
    wet = export(cal, TARGET, options=ExportOptions(slip=0.01))
    assert dry.covariance_parts["twist"]["slip"] == [0.0, 0.0, 0.0]
    assert all(x > 0 for x in wet.covariance_parts["twist"]["slip"])
    assert all(a > b for a, b in zip(wet.params.pose_variance, dry.params.pose_variance,
                                     strict=True) if a != UNUSED_VARIANCE)


def test_fit_on_motions_is_deterministic_and_checks_them():
    robot = _skewed(Robot.nominal_omr4(), [0.5, -0.2, 0.3])
    motions = reference_motion(robot, 0.5, 1.0, 2.0, 100.0)
    a = fit_omni_wheel_drive(Calibration(robot), motions)
    b = fit_omni_wheel_drive(Calibration(robot), motions)
    assert a.params == b.params
    with pytest.raises(InputError):
        fit_omni_wheel_drive(Calibration(robot), [])
    with pytest.raises(InputError):
        reference_motion(robot, -1.0, 1.0, 2.0, 100.0)


# ------------------------------------------------------------------ command line
def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


def test_cli_summary_on_stderr(tmp_path, capsys):
    cal_path = tmp_path / "cal.yaml"
    Calibration(_skewed(Robot.nominal_omr4(), [1.0, -0.5, 0.8]), std=_std(3)).write(cal_path)
    out = tmp_path / "params.yaml"
    assert cli_main.main(["export", str(cal_path), "--to", TARGET, "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "reverse these joints" in captured.err and "leftover" in captured.err
    text = out.read_text()
    assert text.startswith("# omni_wheel_drive_controller parameters")
    doc = yaml.safe_load(text)
    cov = doc["omni_wheel_drive_controller"]["ros__parameters"]["diagonal_covariance"]
    assert len(cov["pose"]) == 6 and len(cov["twist"]) == 6


def test_cli_bad_input(tmp_path, capsys):
    cal_path = tmp_path / "cal.yaml"
    Calibration(Robot.nominal_omr4()).write(cal_path)
    before = cal_path.read_bytes()
    out = tmp_path / "params.yaml"

    assert cli_main.main(["export", str(cal_path), "--to", "diff-drive", "-o", str(out)]) == 2
    assert "unknown export target" in _one_line(capsys)
    assert cli_main.main(["export", str(cal_path), "--to", TARGET, "-o", str(cal_path)]) == 2
    assert "refusing to overwrite" in _one_line(capsys)
    assert cal_path.read_bytes() == before
    assert cli_main.main(["export", str(cal_path), "--to", TARGET,
                          "-o", str(tmp_path / "no" / "p.yaml")]) == 2
    _one_line(capsys)
    assert cli_main.main(["export", str(tmp_path / "missing.yaml"), "--to", TARGET,
                          "-o", str(out)]) == 2
    _one_line(capsys)
    assert cli_main.main(["export", str(cal_path), "--to", TARGET, "-o", str(out),
                          "--rate-hz", "0"]) == 2
    _one_line(capsys)
    assert cli_main.main(["export", str(cal_path), "--to", TARGET, "-o", str(out),
                          "--logs", str(tmp_path / "nothing.mcap")]) == 2
    _one_line(capsys)

    four = Robot("four", 4096.0, tuple(Wheel(f"w{i}", 90.0 * i, 1, 0.03, 0.2)
                                       for i in range(4)))
    four_path = tmp_path / "four.yaml"
    Calibration(four).write(four_path)
    assert cli_main.main(["export", str(four_path), "--to", TARGET, "-o", str(out)]) == 2
    assert "three-wheeled" in _one_line(capsys)

    uneven = Robot("uneven", 4096.0, tuple(Wheel(f"w{i}", b, 1, 0.03, 0.2)
                                           for i, b in enumerate((0.0, 100.0, 240.0))))
    uneven_path = tmp_path / "uneven.yaml"
    Calibration(uneven).write(uneven_path)
    assert cli_main.main(["export", str(uneven_path), "--to", TARGET, "-o", str(out)]) == 2
    assert "evenly spaced" in _one_line(capsys)
    assert not out.exists()
    assert not list(tmp_path.glob(".params.yaml.*"))


def test_cli_slip_from_the_calibration_file(tmp_path, capsys):
    cal_path = tmp_path / "cal.yaml"
    data = Calibration(Robot.nominal_omr4(), std=_std(3)).to_dict()
    data["noise"] = {"slip": 0.01, "mocap_sigma_mm": 0.5, "mocap_sigma_deg": 0.1,
                     "estimated": True}
    cal_path.write_text(yaml.safe_dump(data))
    doc = _run_export(cal_path, tmp_path / "p.yaml", capsys=capsys)
    assert doc["covariance"]["slip"] == 0.01
    assert all(x > 0 for x in doc["covariance"]["twist"]["slip"])
    data["noise"] = {"slip": "a lot"}
    cal_path.write_text(yaml.safe_dump(data))
    assert cli_main.main(["export", str(cal_path), "--to", TARGET,
                          "-o", str(tmp_path / "q.yaml")]) == 2
    assert "noise.slip" in _one_line(capsys)


def test_cli_subprocess_with_logs(optiodom_dir, tmp_path):
    cal_path = tmp_path / "cal.yaml"
    Calibration(_skewed(Robot.optiodom_omni3(), [0.4, 0.2, 1.2]), "per-wheel",
                std=_std(3)).write(cal_path)
    out = tmp_path / "params.yaml"
    proc = subprocess.run(
        [sys.executable, "-m", "calib.cli.main", "export", str(cal_path), "--to", TARGET,
         "-o", str(out),
         "--logs", str(optiodom_dir / "circular" / "221220201701"), "--json"],
        capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["motion_source"] == "logs" and doc["reversed_joints"] == []
    assert len(doc["leftover"]["motions"]) >= 1
    assert doc["leftover"]["summary"]["mean_final_position_m"] > 1e-3
    assert yaml.safe_load(out.read_text())["omni_wheel_drive_controller"]["ros__parameters"][
        "wheel_names"] == ["wheel_1", "wheel_2", "wheel_3"]


# ------------------------------------------------------------------ the file against the controller
#: What ``omni_wheel_drive_controller`` declares, read from ros-controls/ros2_controllers
#: snapshot 94e74de (2026-08-18), ``omni_wheel_drive_controller/src/
#: omni_wheel_drive_controller_parameters.yaml`` (generate_parameter_library): the parameters
#: without a ``default_value``, which the controller cannot configure without, with their type
#: and validation ...
REQUIRED = {
    "wheel_offset": ("double", None),
    "wheel_names": ("string_array", "not_empty<>"),
    "robot_radius": ("double", "gt<>: [0.0]"),
    "wheel_radius": ("double", "gt<>: [0.0]"),
}
#: ... the parameters with a default (``diagonal_covariance.pose`` and ``.twist`` are
#: ``double_array`` of six) ...
OPTIONAL = {"tf_frame_prefix_enable", "tf_frame_prefix", "odom_frame_id", "base_frame_id",
            "diagonal_covariance", "open_loop", "position_feedback", "enable_odom_tf",
            "cmd_vel_timeout"}
#: ... and ``type``, which controller_manager needs to load it (ros-controls/ros2_control
#: 53b9999, ``controller_manager/src/controller_manager.cpp``: "The 'type' param was not
#: defined"), with the class name of ``omni_wheel_drive_controller/omni_wheel_drive_plugin.xml``.
PLUGIN = "omni_wheel_drive_controller/OmniWheelDriveController"


def _check_against_definition(params: dict) -> None:
    assert params["type"] == PLUGIN
    for key, (kind, rule) in REQUIRED.items():
        assert key in params, key
        value = params[key]
        if kind == "double":
            assert isinstance(value, float), (key, value)
        else:
            assert isinstance(value, list) and all(isinstance(v, str) for v in value)
        if rule == "not_empty<>":
            assert value
        if rule == "gt<>: [0.0]":
            assert value > 0.0
    assert set(params) <= set(REQUIRED) | OPTIONAL | {"type"}, set(params)
    for kind in ("pose", "twist"):
        cov = params["diagonal_covariance"][kind]
        assert len(cov) == 6 and all(isinstance(v, float) and v > 0 for v in cov)


def test_the_file_has_every_key_the_controllers_definition_requires(tmp_path, capsys):
    cal_path = tmp_path / "cal.yaml"
    Calibration(_skewed(Robot.nominal_omr4(), [0.3, -0.2, 0.1]), std=_std(3)).write(cal_path)
    out = tmp_path / "params.yaml"
    doc = _run_export(cal_path, out, capsys=capsys)
    parsed = yaml.safe_load(out.read_text())
    assert list(parsed) == ["omni_wheel_drive_controller"]
    assert list(parsed["omni_wheel_drive_controller"]) == ["ros__parameters"]
    _check_against_definition(parsed["omni_wheel_drive_controller"]["ros__parameters"])
    assert doc["controller_type"] == PLUGIN


def test_the_check_against_the_definition_can_fail():
    good = {"type": PLUGIN, "wheel_offset": 0.0, "wheel_names": ["a", "b", "c"],
            "robot_radius": 0.2, "wheel_radius": 0.04,
            "diagonal_covariance": {"pose": [1.0] * 6, "twist": [1.0] * 6}}
    _check_against_definition(good)
    for broken in ({k: v for k, v in good.items() if k != "type"},
                   {k: v for k, v in good.items() if k != "wheel_radius"},
                   {**good, "robot_radius": 0.0}, {**good, "wheel_names": []},
                   {**good, "pose_covariance_diagonal": [0.0] * 6}, {**good, "wheel_offset": 0}):
        with pytest.raises((AssertionError, KeyError)):
            _check_against_definition(broken)


@pytest.mark.parametrize(("name", "key"), [
    ("/robot1/omni_controller", "/robot1/omni_controller"),
    ("robot1/omni_controller", "/robot1/omni_controller"),
    ("/**/omni_controller", "/**/omni_controller"),
    ("omni_controller", "omni_controller"),
])
def test_namespaced_controller_names_become_their_node_key(name, key, tmp_path, capsys):
    cal_path = tmp_path / "cal.yaml"
    Calibration(Robot.nominal_omr4(), std=_std(3)).write(cal_path)
    out = tmp_path / "params.yaml"
    doc = _run_export(cal_path, out, "--controller-name", name, capsys=capsys)
    text = out.read_text()
    parsed = yaml.safe_load(text)
    assert list(parsed) == [key] and doc["node_key"] == key
    _check_against_definition(parsed[key]["ros__parameters"])
    assert list(doc["parameters"]) == [key]
    assert f"# Node {key}, type {PLUGIN}" in text


def test_the_update_rate_assumed_is_said_in_the_file_and_the_summary(tmp_path, capsys):
    cal_path = tmp_path / "cal.yaml"
    Calibration(Robot.nominal_omr4(), std=_std(3)).write(cal_path)
    out = tmp_path / "params.yaml"
    assert cli_main.main(["export", str(cal_path), "--to", TARGET, "-o", str(out),
                          "--rate-hz", "250", "--horizon-s", "2"]) == 0
    err = capsys.readouterr().err
    assert "update_rate assumed: 250 Hz" in err
    header = [line for line in out.read_text().splitlines() if line.startswith("#")]
    assert any(line.startswith("# update_rate assumed: 250 Hz (the controller_manager's "
                               "update_rate") for line in header), header
    doc = _run_export(cal_path, tmp_path / "q.yaml", "--rate-hz", "250", "--horizon-s", "2",
                      capsys=capsys)
    assert doc["update_rate_hz"] == 250.0


# ------------------------------------------------------------------ warnings and refusals
def test_a_controller_that_misses_the_velocity_is_warned_about_in_words():
    """Issue 18 item 7: 30 deg skews leave the controller about a third off: said, with the %."""
    robot = _skewed(Robot.nominal_omr4(), [30.0, -30.0, 0.0])
    fit = export(Calibration(robot, std=_std(3)), TARGET,
                 options=ExportOptions(horizon_s=2.0))
    share = 100 * fit.rms_velocity_error_m_s / fit.rms_speed_m_s
    assert share > 25
    words = [w for w in fit.warnings if "misses the calibrated velocity" in w]
    assert len(words) == 1
    assert f"by {share:.1f} % of the speed" in words[0] and "more than 5 %" in words[0]
    small = export(Calibration(_skewed(Robot.nominal_omr4(), [0.5, -0.3, 0.2]), std=_std(3)),
                   TARGET, options=ExportOptions(horizon_s=2.0))
    assert 0 < small.rms_velocity_error_m_s < 0.05 * small.rms_speed_m_s
    assert not [w for w in small.warnings if "misses" in w]


def test_the_warning_reaches_stderr_and_the_file(tmp_path, capsys):
    cal_path = tmp_path / "cal.yaml"
    Calibration(_skewed(Robot.nominal_omr4(), [30.0, -30.0, 0.0]), std=_std(3)).write(cal_path)
    out = tmp_path / "params.yaml"
    assert cli_main.main(["export", str(cal_path), "--to", TARGET, "-o", str(out), "--json",
                          "--horizon-s", "2"]) == 0
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("export: warning: the controller's model "
                                                   "misses the calibrated velocity by ")
    assert any("misses" in w for w in json.loads(captured.out)["warnings"])
    assert "# warning: the controller's model misses" in out.read_text()


@pytest.mark.parametrize(("std", "horizon_s", "message", "fine"), [
    # at the reader's limits (radius and arm sd = the value, skews 45 deg): no heading is left;
    # fine with a tenth of that uncertainty
    ({"radius_m": 0.04, "arm_m": 0.2, "skew_deg": 45.0}, 5.0,
     r"pose variance of yaw would be 50\.4 rad\^2 \(sd 407 deg\), more than a heading can be "
     r"uncertain \(180 deg sd\)", (0.1, 5.0)),
    # a long horizon takes the pose variance beyond the unused axes' 1e6; fine over 10 s
    ({"radius_m": 0.002, "arm_m": 1e-5, "skew_deg": 0.001}, 3000.0,
     r"pose variance of x would be .* m\^2, not below the 1e\+06 written for the axes a planar "
     r"robot never measures", (1.0, 10.0)),
])
def test_absurd_covariances_are_refused_not_written(std, horizon_s, message, fine):
    robot = Robot.nominal_omr4()

    def fit(scale: float, horizon: float) -> None:
        cal = Calibration(robot, std=tuple({k: v * scale for k, v in std.items()}
                                           for _ in range(3)))
        motions = reference_motion(robot, 0.5, 1.0, horizon, 20.0)[:4]
        fit_omni_wheel_drive(cal, motions, ExportOptions(rate_hz=20.0, horizon_s=horizon))

    with pytest.raises(InputError, match=message):
        fit(1.0, horizon_s)
    fit(*fine)


def test_a_calibration_built_in_code_meets_the_readers_bounds():
    robot = Robot.nominal_omr4()
    cal = Calibration(robot, std=_std(3, 0.01, 0.05, 1e-4))  # radius sd 50 mm on 40 mm
    with pytest.raises(RobotFileError, match=r"wheels\[0\]\.std: field 'radius_m' is 0\.05 m"):
        export(cal, TARGET)
