"""``omnical robot init / show`` and the wheel check: robot files from the data, every wrong
wheel named in one message."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.cli.main import main
from calib.errors import InputError, LogError, RobotMismatchError
from calib.io import read_logs
from calib.plausibility import check_wheel_directions, findings
from calib.robot import PRESETS, Robot, load_robot
from calib.robot_init import (
    fit_wheels,
    nominal_direction,
    robot_file_text,
    template_text,
    wheel_fixes,
)

ROOT = Path(__file__).resolve().parents[1]
SESSIONS = ("circular/221220201643", "circular/221220201701", "circular/221220201716",
            "square/221220201934", "joystick/221220202228")
EXCITING = ROOT / "datasets" / "omr4_a_exciting.mcap"
CIRCLE = ROOT / "datasets" / "omr4_c_circle.mcap"
OMNI3 = Robot.preset("optiodom-omni3")
OMR4 = Robot.preset("omr4")


def _flip(robot: Robot, i: int) -> Robot:
    wheels = list(robot.wheels)
    wheels[i] = replace(wheels[i], encoder_sign=-wheels[i].encoder_sign)
    return replace(robot, wheels=tuple(wheels))


def _swap_betas(robot: Robot, i: int, j: int) -> Robot:
    wheels = list(robot.wheels)
    wheels[i] = replace(robot.wheels[i], beta_deg=robot.wheels[j].beta_deg)
    wheels[j] = replace(robot.wheels[j], beta_deg=robot.wheels[i].beta_deg)
    return replace(robot, wheels=tuple(wheels))


@pytest.mark.parametrize("session", SESSIONS)
def test_init_from_each_optiodom_session_gives_the_preset(
        optiodom_dir: Path, session: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.yaml"
    assert main(["robot", "init", "-o", str(out), "--from", str(optiodom_dir / session)]) == 0
    robot = load_robot(out)
    assert robot.ticks_per_rev == OMNI3.ticks_per_rev == 12288
    assert [w.beta_deg for w in robot.wheels] == [30.0, 150.0, 270.0]
    assert [w.encoder_sign for w in robot.wheels] == [-1, -1, -1]
    assert robot.wheel_names == OMNI3.wheel_names
    # The lengths are the metadata's within a few per cent (marker offset, real wheels).
    np.testing.assert_allclose(robot.radius, OMNI3.radius, rtol=0.05)
    np.testing.assert_allclose(robot.arm, OMNI3.arm, rtol=0.06)
    assert wheel_fixes(OMNI3, read_logs(optiodom_dir / session)) is None
    table = capsys.readouterr().out
    assert table.splitlines()[0].split()[:3] == ["wheel", "fitted_deg", "beta_deg"]


def test_init_with_the_preset_says_it_matches(optiodom_dir: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.yaml"
    session = str(optiodom_dir / SESSIONS[-1])
    assert main(["robot", "init", "-o", str(out), "--from", session,
                 "--preset", "optiodom-omni3", "--json"]) == 0
    summary = yaml.safe_load(capsys.readouterr().out)
    assert summary["preset_fixes"] == []
    assert summary["robot"]["name"] == "optiodom-omni3"
    assert load_robot(out).name == "optiodom-omni3"


def test_robot_files_round_trip(tmp_path: Path) -> None:
    """Every text written loads with the robot reader as the robot it was written from."""
    for name in PRESETS:
        robot = Robot.preset(name)
        path = tmp_path / f"{name}.yaml"
        path.write_text(robot_file_text(robot, ["a note"]))
        assert Robot.from_yaml(path) == robot
    odd = replace(OMR4.with_name("r: 1 # x"), ticks_per_rev=1234.5, wheels=tuple(
        replace(w, name=f"w'{i}\"", radius_m=1e-5, arm_m=12.0, skew_deg=-1e-7)
        for i, w in enumerate(OMR4.wheels)))
    path.write_text(robot_file_text(odd))
    assert Robot.from_yaml(path) == odd
    path.write_text(template_text())
    assert Robot.from_yaml(path) == OMR4.with_name("my_robot")


def test_template_explains_every_field(tmp_path: Path) -> None:
    out = tmp_path / "t.yaml"
    assert main(["robot", "init", "-o", str(out)]) == 0
    text = out.read_text()
    for field in ("format", "name", "ticks_per_rev", "beta_deg", "encoder_sign", "radius_m",
                  "arm_m", "skew_deg", "topics"):
        assert any(line.startswith("#") and field in line for line in text.splitlines()), field
    assert "counter-clockwise" in text and "beta_deg - skew_deg" in text
    assert load_robot(out) == OMR4.with_name("t")
    other = tmp_path / "o.yaml"
    assert main(["robot", "init", "-o", str(other), "--preset", "optiodom-omni3",
                 "--joints-topic", "/wheels"]) == 0
    assert load_robot(other).topics.joints == "/wheels"
    assert main(["robot", "init", "-o", str(other), "--counter-bits", "16"]) == 2


def test_show_prints_the_preset(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot", "show", "optiodom-omni3"]) == 0
    text = capsys.readouterr().out
    assert Robot.from_dict(yaml.safe_load(text)) == OMNI3
    with pytest.raises(SystemExit) as exc:
        main(["robot", "show", "nope"])
    assert exc.value.code == 2


@pytest.mark.parametrize(("bad", "expected"), [
    (_flip(OMR4, 1), "wheels[0] 'wheel_1': ok; wheels[1] 'wheel_2': encoder_sign -1 -> +1; "
                     "wheels[2] 'wheel_3': ok"),
    (_swap_betas(OMR4, 0, 2), "wheels[0] 'wheel_1': beta_deg 240 -> 0; wheels[1] 'wheel_2': "
                              "ok; wheels[2] 'wheel_3': beta_deg 0 -> 240"),
])
def test_a_wrong_robot_file_gets_one_message_for_every_wheel(
        bad: Robot, expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.yaml"
    bad.write(path)
    code = main(["evaluate", str(EXCITING), "--robot", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert expected in err, err
    assert "omnical robot init --from LOG" in err


def test_optiodom_wheels_in_another_order_are_all_named(optiodom_dir: Path) -> None:
    run = read_logs(optiodom_dir / SESSIONS[-1])[0]
    reordered = replace(OMNI3, wheels=(OMNI3.wheels[1], OMNI3.wheels[2], OMNI3.wheels[0]))
    with pytest.raises(RobotMismatchError) as exc:
        check_wheel_directions(run, reordered)
    msg = str(exc.value)
    assert "wheels[0] 'wheel_2': beta_deg 150 -> 30" in msg
    assert "wheels[1] 'wheel_3': beta_deg 270 -> 150" in msg
    assert "wheels[2] 'wheel_1': beta_deg 30 -> 270" in msg
    flipped = _flip(_flip(OMNI3, 0), 2)
    with pytest.raises(RobotMismatchError) as exc:
        check_wheel_directions(run, flipped)
    assert ("wheels[0] 'wheel_1': encoder_sign +1 -> -1; wheels[1] 'wheel_2': ok; "
            "wheels[2] 'wheel_3': encoder_sign +1 -> -1") in str(exc.value)
    check_wheel_directions(run, OMNI3)
    assert findings(run, OMNI3) == []


def test_data_that_do_not_determine_the_wheels(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """A circle at one speed does not determine the wheels: refused, no file. A flipped sign
    is still named in it (the prediction of the ticks needs no such motion)."""
    out = tmp_path / "r.yaml"
    assert main(["robot", "init", "-o", str(out), "--from", str(CIRCLE)]) == 2
    err = capsys.readouterr().err
    assert "does not determine the wheels' directions and signs" in err
    assert len(err.splitlines()) == 1 and not out.exists()
    assert not list(tmp_path.iterdir())
    circle = read_logs(CIRCLE, OMR4)[0]
    check_wheel_directions(circle, OMR4)
    with pytest.raises(RobotMismatchError, match=r"wheels\[0\] 'wheel_1': encoder_sign -1 -> "
                       r"\+1; wheels\[1\] 'wheel_2': ok; wheels\[2\] 'wheel_3': ok"):
        check_wheel_directions(circle, _flip(OMR4, 0))


def test_a_resolution_is_needed(tmp_path: Path) -> None:
    runs = [replace(r, ticks_per_rev=None) for r in read_logs(EXCITING)]
    with pytest.raises(InputError, match="does not record its tick resolution"):
        fit_wheels(runs)
    fits = fit_wheels(runs, 28000.0)
    assert [w.encoder_sign for w in fits.wheels] == [1, 1, 1]
    other = [replace(runs[0], ticks_per_rev=1000.0)]
    with pytest.raises(InputError, match="records 1000 ticks per revolution"):
        fit_wheels(other, 28000.0)
    still = [replace(runs[0], gt_pose=np.zeros_like(runs[0].gt_pose))]
    with pytest.raises(LogError, match=r"steps of 0\.2 s with ground-truth motion"):
        fit_wheels(still, 28000.0)


def test_the_output_is_never_an_input(optiodom_dir: Path, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    session = tmp_path / "s"
    shutil.copytree(optiodom_dir / SESSIONS[0], session)
    target = next(session.glob("*_run-01.csv"))
    before = target.read_bytes()
    code = main(["robot", "init", "-o", str(target), "--from", str(session)])
    assert code == 2 and target.read_bytes() == before
    assert len(capsys.readouterr().err.splitlines()) == 1


def test_nominal_direction() -> None:
    assert nominal_direction(29.5) == 30.0
    assert nominal_direction(358.8) == 0.0
    assert nominal_direction(-91.0) == 270.0
    assert nominal_direction(37.44) == 37.4


def test_skews_the_estimators_accept_are_not_wrong_wheels() -> None:
    """True skews of 25 deg under a nominal file (skew 0) pass; the same wheel given another
    wheel's direction does not."""
    from sim import exciting, simulate_run

    rng = np.random.default_rng(5)
    wheels = tuple(replace(w, skew_deg=s) for w, s in zip(OMR4.wheels, (25.0, -25.0, 20.0),
                                                          strict=True))
    truth = replace(OMR4, wheels=wheels)
    run = simulate_run(OMR4, truth, exciting(rng, 30.0), 30.0, rng).log
    check_wheel_directions(run, OMR4)
    with pytest.raises(RobotMismatchError, match=r"wheels\[1\] 'wheel_2': beta_deg 240 -> 120"):
        check_wheel_directions(run, _swap_betas(OMR4, 1, 2))
