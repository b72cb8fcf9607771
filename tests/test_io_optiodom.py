"""OptiOdom sessions: the shared sample read run by run, the metadata robot, synthetic sessions."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calib.errors import InputError, WheelMismatchError
from calib.io import detect_format, read_log, read_logs, read_optiodom_robot
from calib.io.optiodom import read_metadata
from calib.robot import Robot

SESSION = "square/221220201934"


def test_session_gives_one_run_per_file(optiodom_dir: Path) -> None:
    folder = optiodom_dir / SESSION
    runs = read_logs(folder)
    assert [r.name for r in runs] == [f"221220201934_run-{i:02d}" for i in range(1, 12)]
    for r in runs:
        raw = np.loadtxt(folder / f"{r.name}.csv", delimiter=",")
        assert r.meta["format"] == "optiodom"
        assert r.wheel_names == ("wheel_1", "wheel_2", "wheel_3")
        assert r.ticks_per_rev == 12 * 1024
        np.testing.assert_allclose(r.enc_t, raw[:, 0], rtol=0, atol=5e-10)  # ns-rounded
        np.testing.assert_array_equal(r.gt_t, r.enc_t)
        np.testing.assert_array_equal(r.gt_pose, raw[:, 1:4])
        # the first row is the start; later rows add their increments
        np.testing.assert_array_equal(r.ticks[0], 0)
        np.testing.assert_array_equal(np.diff(r.ticks, axis=0), raw[1:, 4:])
        assert r.meta["first_row_ticks"] == raw[0, 4:].astype(int).tolist()
        np.testing.assert_allclose(np.median(np.diff(r.enc_t)), 0.04)


def test_run_meta_keeps_the_metadata_times(optiodom_dir: Path) -> None:
    runs = read_logs(optiodom_dir / SESSION)
    r3 = runs[2]
    assert (r3.meta["gt_ti"], r3.meta["gt_tf"], r3.meta["odo_ti"], r3.meta["odo_tf"]) == (
        2.77, 55.17, 0.0, 51.36)
    assert r3.meta["session"] == "221220201934" and r3.meta["run"] == 3
    assert r3.meta["imarkers"] == [4, 1, 3]
    assert "ngear 12 x encRes 1024" in r3.meta["ticks_per_rev_source"]


def test_a_single_run_file_reads_with_its_metadata(optiodom_dir: Path) -> None:
    path = optiodom_dir / SESSION / "221220201934_run-05.csv"
    assert detect_format(path) == "optiodom"
    run = read_log(path)
    ref = read_logs(optiodom_dir / SESSION)[4]
    assert run.name == ref.name and run.meta == ref.meta
    np.testing.assert_array_equal(run.ticks, ref.ticks)
    with pytest.raises(InputError, match="holds 11 runs"):
        read_log(optiodom_dir / SESSION)


def test_metadata_robot(optiodom_dir: Path) -> None:
    robot = read_optiodom_robot(optiodom_dir / SESSION)
    assert robot == Robot.optiodom_omni3()
    assert robot.ticks_per_rev == 12288
    np.testing.assert_allclose(robot.radius, 0.051)
    np.testing.assert_allclose(robot.arm, 0.195)
    np.testing.assert_allclose(np.degrees(robot.beta), [30, 150, 270])
    np.testing.assert_array_equal(robot.encoder_sign, -1)


def test_every_shared_session_reads(optiodom_dir: Path) -> None:
    counts = {f"{s.parent.name}/{s.name}": len(read_logs(s))
              for s in sorted(optiodom_dir.glob("*/*")) if s.is_dir()}
    assert counts == {"circular/221220201643": 4, "circular/221220201701": 12,
                      "circular/221220201716": 4, "square/221220201934": 11,
                      "joystick/221220202228": 4}


def write_session(folder: Path, *, li: str = "0.2", di: str = "0.1,0.104,0.098",
                  n_runs: int = 2) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    times = ",".join(str(1.5 + i) for i in range(n_runs))
    (folder / "S1_metadata.csv").write_text(
        "type,omni3,,\nngear,10,,\nencRes,2048,,\n"
        f"Li,{li},,\nDi,{di}\nThi,,,\nN,{n_runs},,\nL,,,\nimarkers,1,2,3\n"
        f"gt_ti,{times}\ngt_tf,{times}\nodo_ti,{times}\nodo_tf,{times}\n")
    for k in range(1, n_runs + 1):
        rows = ["0,0,0,0,5,-5,1"] + [f"{0.1 * i:.1f},{i},{k - 1},{0.1 * i},1,{-i},2"
                                      for i in range(1, 6)]
        (folder / f"S1_run-{k:02d}.csv").write_text("\n".join(rows) + "\n")
    return folder


def test_synthetic_session_robot_and_ticks(tmp_path: Path) -> None:
    folder = write_session(tmp_path / "s")
    robot = read_optiodom_robot(folder)
    assert robot.ticks_per_rev == 20480
    np.testing.assert_allclose(robot.radius, [0.05, 0.052, 0.049])
    np.testing.assert_allclose(robot.arm, 0.2)
    md = read_metadata(folder / "S1_metadata.csv")
    assert md.n_runs == 2 and md.per_run["gt_ti"] == (1.5, 2.5)
    run = read_logs(folder)[1]
    assert run.name == "S1_run-02" and run.meta["gt_ti"] == 2.5
    np.testing.assert_array_equal(run.ticks[:, 0], [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(run.ticks[:, 1], [0, -1, -3, -6, -10, -15])
    assert run.meta["first_row_ticks"] == [5, -5, 1]


def test_positional_wheels_take_the_robot_names(tmp_path: Path) -> None:
    folder = write_session(tmp_path / "s")
    base = read_optiodom_robot(folder)
    names = ("front_left", "front_right", "back")
    robot = replace(base, wheels=tuple(replace(w, name=n)
                                       for w, n in zip(base.wheels, names, strict=True)))
    run = read_logs(folder, robot)[0]
    assert run.wheel_names == names
    assert run.ticks_per_rev == base.ticks_per_rev
    four = replace(base, wheels=(*base.wheels, replace(base.wheels[0], name="wheel_4")))
    with pytest.raises(WheelMismatchError, match=r"3 wheel columns.*4 wheels"):
        read_logs(folder, four)
