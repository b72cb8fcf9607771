"""Hostile names and absurd numbers against ``export`` and ``odom`` (issues 17.5, 18.3, 18.4, 18.7).

One table of argv, exit code and the one stderr line, run in-process as
``test_cli_bad_input`` does (rows that exit 2 leave their folder byte for byte as it was); rows
that exit 0 also check the file they wrote: it parses as YAML with exactly one top-level node,
whose name and wheel names follow ROS's rules. A hypothesis property states the same for any
names the calibration reader accepts.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_cli_bad_input import OMR4, _set, _snapshot, mcap, robot_yaml, run_in_process

from calib.errors import InputError, RobotFileError
from calib.export import (
    CONTROLLER_TYPE,
    ExportOptions,
    check_exportable,
    fit_omni_wheel_drive,
    parameter_file,
    reference_motion,
)
from calib.robot import Calibration
from calib.ros_names import check_joint_name, node_key, node_name_problem

TARGET = "omni-wheel-drive-controller"
EVIL = "omr4\nevil_node: {ros__parameters: {wheel_radius: 99}}"
#: The same, with the rest of the old header's line commented out: two nodes, exit 0, before.
EVIL_COMMENTED = EVIL + "\n#"


def _export(tmp: Path, cal: Path, *extra: str) -> list[str]:
    return ["export", str(cal), "--to", TARGET, "-o", str(tmp / "params.yaml"), "--json",
            "--horizon-s", "2", *extra]


def _named(edit: Callable[[dict], None], *extra: str, name: str = "cal.yaml"
           ) -> Callable[[Path], list[str]]:
    return lambda t: _export(t, robot_yaml(t, edit, name=name), *extra)


def _controller(name: str) -> Callable[[Path], list[str]]:
    return lambda t: _export(t, robot_yaml(t), "--controller-name", name)


def _scale_covariance(factor: float) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        d["covariance"]["matrix"] = (np.array(d["covariance"]["matrix"]) * factor).tolist()

    return edit


def _skews(*skews: float) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        for w, s in zip(d["wheels"], skews, strict=True):
            w["skew_deg"] = s

    return edit


def _at_the_readers_limits(d: dict) -> None:
    """Every std as large as the reader accepts (radius and arm sd = the value, skews 45 deg)."""
    for w in d["wheels"]:
        w["std"].update(radius_m=0.04, arm_m=0.2, skew_deg=45.0)
    d.pop("covariance")


def _odom(*extra: str, edit: Callable[[dict], None] | None = None
          ) -> Callable[[Path], list[str]]:
    return lambda t: ["odom", str(mcap(t)), "--robot", str(robot_yaml(t, edit)), "-o",
                      str(t / "odom.mcap"), *extra]


def one_node(path: Path, key: str = "omni_wheel_drive_controller") -> dict:
    """The file's one node (asserting there is exactly one, named ``key``, ROS-valid)."""
    text = path.read_text(encoding="utf-8")
    doc = yaml.safe_load(text)
    assert isinstance(doc, dict) and list(doc) == [key], list(doc)
    assert node_name_problem(node_key(key).name) is None
    params = doc[key]["ros__parameters"]
    assert params["type"] == CONTROLLER_TYPE
    for name in params["wheel_names"]:
        check_joint_name(name)
    head, _, _ = text.partition(f"{key}:\n")
    assert head and all(line.startswith("# ") for line in head.splitlines()), head
    return params


@dataclass(frozen=True)
class Row:
    """``setup(tmp) -> argv``, exit code, the pattern of the one stderr line (None: no stderr),
    and for an exit 0 a check of the folder afterwards."""

    id: str
    setup: Callable[[Path], list[str]]
    code: int
    pattern: str | None
    check: Callable[[Path], object] | None = None


def _evil_header(t: Path) -> None:
    params = one_node(t / "params.yaml")
    assert params["wheel_radius"] == pytest.approx(0.04)
    header = (t / "params.yaml").read_text().splitlines()[0]
    assert "(robot omr4\\nevil_node: {ros__parameters: {wheel_radius: 99}})" in header


ROWS = [
    # ---- issue 18 item 4: names that are not ROS names, and YAML injection
    Row("controller-name-newline", _controller("a\nb"), 2,
        r"controller name 'a\\nb' is not a ROS 2 node name: node name must not contain "
        r"characters other than alphanumerics or '_'$"),
    Row("controller-name-leading-digit", _controller("1abc"), 2,
        r"controller name '1abc' is not a ROS 2 node name: node name must not start with a "
        r"number$"),
    Row("controller-name-anchor", _controller("&anc"), 2,
        r"controller name '&anc' is not a ROS 2 node name: node name must not contain"),
    Row("controller-name-tab", _controller("a\tb"), 2,
        r"controller name 'a\\tb' is not a ROS 2 node name"),
    Row("controller-name-300-characters", _controller("a" * 300), 2,
        r"controller name 'a{57}'\.\.\. is not a ROS 2 node name: node name length should not "
        r"exceed '255'$"),
    Row("controller-name-yaml-flow", _controller("c: {x: 1}"), 2,
        r"controller name 'c: \{x: 1\}' is not a ROS 2 node name"),
    Row("controller-namespace-trailing-slash", _controller("/robot1/"), 2,
        r"controller name '/robot1/' is not a ROS 2 node name: node name must not be empty$"),
    Row("controller-namespace-repeated-slash", _controller("/robot1//c"), 2,
        r"namespace must not contain repeated '/'$"),
    Row("controller-namespace-leading-digit", _controller("/1robot/c"), 2,
        r"namespace must not have a token that starts with a number$"),
    Row("wheel-name-newline-injection",
        _named(_set("wheels.0.name", "wheel_1\nevil_node: {ros__parameters: {x: 1}}")), 2,
        r"wheel name \(a joint of wheel_names\) 'wheel_1\\nevil_node: \{ros__parameters: "
        r"\{x: 1\}\}' is not a ROS name: a ROS name must not contain characters other than "
        r"alphanumerics or '_'$"),
    Row("wheel-name-leading-digit", _named(_set("wheels.1.name", "1abc")), 2,
        r"wheel name \(a joint of wheel_names\) '1abc' is not a ROS name: a ROS name must not "
        r"start with a number$"),
    Row("wheel-name-anchor", _named(_set("wheels.2.name", "&anc")), 2,
        r"wheel name \(a joint of wheel_names\) '&anc' is not a ROS name"),
    Row("wheel-name-tab", _named(_set("wheels.2.name", "w\t3")), 2,
        r"wheel name \(a joint of wheel_names\) 'w\\t3' is not a ROS name"),
    Row("wheel-name-300-characters", _named(_set("wheels.0.name", "w" * 300)), 2,
        r"is not a ROS name: longer than 255 characters$"),
    Row("calibration-name-injection-is-escaped", _named(_set("name", EVIL)), 0, None,
        _evil_header),
    Row("calibration-name-injection-with-a-trailing-comment",
        _named(_set("name", EVIL_COMMENTED)), 0, None, lambda t: one_node(t / "params.yaml")),
    Row("calibration-name-unicode-line-separators",
        _named(_set("name", "r\u2028evil: 1\x85more: 2\rx: 3")), 0, None,
        lambda t: one_node(t / "params.yaml")),
    Row("calibration-path-with-a-newline", _named(lambda d: None, name="c\nevil: 1.yaml"), 0,
        None, lambda t: one_node(t / "params.yaml")),
    # ---- issue 17 item 5: namespaced controllers
    Row("controller-namespaced",
        _controller("/robot1/omni_controller"), 0, None,
        lambda t: one_node(t / "params.yaml", "/robot1/omni_controller")),
    Row("controller-wildcard-namespace",
        _controller("/**/omni_controller"), 0, None,
        lambda t: one_node(t / "params.yaml", "/**/omni_controller")),
    # ---- issue 18 item 3: absurd numbers
    Row("covariance-scaled-1e8", _named(_scale_covariance(1e8)), 2,
        r"cal\.yaml: covariance entry 'skew_1' has a standard deviation of 100 deg, more than "
        r"the 45 deg a calibrated skew may have$"),
    Row("covariance-radius-57-mm", _named(_set("covariance.matrix.3.3", 0.057**2)), 2,
        r"cal\.yaml: covariance entry 'radius' has a standard deviation of 0\.057 m, more than "
        r"the radius itself \(0\.04 m\)$"),
    Row("covariance-scaled-1e300", _named(_scale_covariance(1e300)), 2,
        r"covariance entry 'skew_1' has a standard deviation of 1e\+148 deg"),
    Row("std-radius-above-the-radius", _named(_set("wheels.2.std.radius_m", 0.05)), 2,
        r"cal\.yaml: wheels\[2\]\.std: field 'radius_m' is 0\.05 m, more than the radius "
        r"itself \(0\.04 m\)$"),
    Row("std-arm-above-the-arm", _named(_set("wheels.0.std.arm_m", 0.3)), 2,
        r"wheels\[0\]\.std: field 'arm_m' is 0\.3 m, more than the arm itself \(0\.2 m\)$"),
    Row("std-skew-above-45-deg", _named(_set("wheels.1.std.skew_deg", 50.0)), 2,
        r"wheels\[1\]\.std: field 'skew_deg' is 50 deg, more than the 45 deg a calibrated skew "
        r"may have$"),
    Row("export-pose-variance-beyond-any-heading",
        _named(_at_the_readers_limits, "--horizon-s", "5", "--rate-hz", "20"), 2,
        r"the exported pose variance of yaw would be .* rad\^2 \(sd \d+ deg\), more than a "
        r"heading can be uncertain \(180 deg sd\)"),
    Row("odom-covariance-scaled-1e8", _odom(edit=_scale_covariance(1e8)), 2,
        r"covariance entry 'skew_1' has a standard deviation of 100 deg"),
    Row("odom-slip-1e6", _odom("--slip", "1e6"), 2, r"--slip must be at most 10, got '1e6'$"),
    Row("odom-slip-1e100", _odom("--slip", "1e100"), 2,
        r"--slip must be at most 10, got '1e100'$"),
    Row("odom-slip-1e300", _odom("--slip", "1e300"), 2,
        r"--slip must be at most 10, got '1e300'$"),
    Row("odom-slip-inf", _odom("--slip", "inf"), 2,
        r"--slip must be a non-negative number, got 'inf'$"),
    Row("odom-slip-negative", _odom("--slip", "-0.1"), 2,
        r"--slip must be a non-negative number, got '-0\.1'$"),
    Row("calibrate-slip-above-the-files-bound",
        lambda t: ["calibrate", str(mcap(t)), "--robot", "omr4", "-o", str(t / "c.yaml"),
                   "--slip", "20"], 2, r"--slip must be at most 10, got '20'$"),
    Row("calibrate-mocap-deg-above-the-files-bound",
        lambda t: ["calibrate", str(mcap(t)), "--robot", "omr4", "-o", str(t / "c.yaml"),
                   "--mocap-sigma-deg", "400"], 2,
        r"--mocap-sigma-deg must be at most 360, got '400'$"),
    # ---- issue 18 item 7: a controller that misses the velocity is warned about
    Row("export-30-deg-skews-warns", _named(_skews(30.0, -30.0, 0.0)), 0,
        r"^export: warning: the controller's model misses the calibrated velocity by 3\d\.\d % "
        r"of the speed \(RMS [\d.]+ mm/s of [\d.]+ mm/s\), more than 5 %",
        lambda t: one_node(t / "params.yaml")),
    Row("export-small-skews-do-not-warn", _named(_skews(0.5, -0.3, 0.2)), 0, None,
        lambda t: one_node(t / "params.yaml")),
]


@pytest.mark.parametrize("row", ROWS, ids=[r.id for r in ROWS])
def test_each_hostile_input_gets_its_exit_code_and_line(
        row: Row, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, captured, before = run_in_process(row.setup, tmp_path, capsys)
    err = captured.err
    assert code == row.code, err
    lines = err.splitlines()
    if row.pattern is None:
        assert err == "", err
    else:
        assert len(lines) == 1, err
        assert re.search(row.pattern, lines[0]), lines[0]
    if row.code == 2:
        assert lines[0].startswith("omnical: error: "), lines[0]
        assert _snapshot(tmp_path) == before, "a command that exits 2 must leave its files alone"
    else:
        assert json.loads(captured.out)["output"].endswith("params.yaml")
        assert row.check is not None
        row.check(tmp_path)


# ---------------------------------------------------------------------- the property
@pytest.fixture(scope="module")
def base_fit():
    """One fit of the nominal robot on a short reference motion (names are swapped in)."""
    cal = Calibration(OMR4, std=tuple({"radius_m": 1e-5, "arm_m": 1e-4, "skew_deg": 0.01}
                                      for _ in range(3)))
    return fit_omni_wheel_drive(cal, reference_motion(OMR4, 0.5, 1.0, 0.5, 20.0),
                                ExportOptions(rate_hz=20.0, horizon_s=0.5))


_ROS = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,12}", fullmatch=True)
_ANY = st.text(st.characters(codec="utf-8"), max_size=24)
_HOSTILE = ["1abc", "&anc", "a\tb", "a" * 300, EVIL, EVIL_COMMENTED, "~x", "a\u2028b: 1", "*x",
            "[a]", "'q'", "!!str s", "wheel_1\n# c", "x\r\ny: 1"]
_NAME = st.one_of(_ROS, _ANY, st.sampled_from(_HOSTILE))
_CONTROLLER = st.one_of(_NAME, st.builds(lambda a, b: f"/{a}/{b}", _ROS, _ROS),
                        st.builds(lambda a: f"/**/{a}", _ROS), st.builds("{}/{}".format, _NAME,
                                                                         _NAME))


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(robot_name=_NAME, wheel_names=st.lists(_NAME, min_size=3, max_size=3),
       controller=_CONTROLLER, source=_ANY)
def test_whatever_the_reader_accepts_exports_one_ros_node_or_is_refused_in_one_line(
        base_fit, robot_name: str, wheel_names: list[str], controller: str, source: str) -> None:
    d = Calibration(OMR4).to_dict()
    d["name"] = robot_name
    for w, name in zip(d["wheels"], wheel_names, strict=True):
        w["name"] = name
    try:
        cal = Calibration.from_dict(yaml.safe_load(yaml.safe_dump(d)), "c.yaml")
    except RobotFileError:
        return  # the reader refuses it (duplicate or empty names ...): nothing to export
    try:
        check_exportable(cal, TARGET)
        ExportOptions(controller_name=controller)
    except InputError as exc:
        assert len(str(exc).splitlines()) == 1 and str(exc).isprintable(), str(exc)
        return
    names = cal.robot.wheel_names
    fit = replace(base_fit, params=replace(base_fit.params, wheel_names=tuple(
        names[j] for j in base_fit.mapping.order)), reversed_joints=names)
    text = parameter_file(fit, controller, source=source, robot_name=cal.robot.name)
    key = node_key(controller).key
    doc = yaml.safe_load(text)
    assert list(doc) == [key]
    params = doc[key]["ros__parameters"]
    assert sorted(params["wheel_names"]) == sorted(names)
    for name in params["wheel_names"]:
        check_joint_name(name)
    assert text.count(f"\n{key}:\n") + text.startswith(f"{key}:\n") == 1
    head = text[: text.index(f"\n{key}:\n") + 1]
    assert all(line.startswith("# ") and line.isprintable() for line in head.splitlines())
