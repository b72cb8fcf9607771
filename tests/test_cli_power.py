"""``omnical power``: files, verdict, exit codes (function call and one real subprocess)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calib.cli.main import main
from sim.power_report import CSV_COLUMNS, CSV_NAME, PNG_NAME

COARSE = ["--speed-step", "0.5", "--accel-step", "0.5", "--direction-step", "30"]


def test_power_writes_png_and_csv_and_prints_json(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "study"
    assert main(["power", "--robot", "omr4", "-o", str(out), "--json", *COARSE]) == 0
    summary = json.loads(capsys.readouterr().out)
    png = (out / PNG_NAME).read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    lines = (out / CSV_NAME).read_text().splitlines()
    assert lines[0].split(",") == list(CSV_COLUMNS)
    assert len(lines) == 1 + 7 * 7 * 12
    table = np.loadtxt(out / CSV_NAME, delimiter=",", skiprows=1)
    admissible = table[:, CSV_COLUMNS.index("admissible")]
    worst = table[:, CSV_COLUMNS.index("worst_ratio")]
    np.testing.assert_array_equal(admissible == 1, worst <= 1)
    assert table[0, :3].tolist() == [0.0, 0.0, 0.0] and admissible[0] == 1
    dp = summary["design_point"]
    assert dp["speed_mps"] == pytest.approx(10 / 3.6)
    assert dp["feasible_in_some_direction"] is False
    assert dp["worst_case"]["gear input speed"]["motor_speed_rpm"] > 8000
    assert summary["max_cruise_speed_mps"]["best_direction"] == pytest.approx(2.764, abs=2e-3)
    assert not list(out.glob(".*.part"))


def test_power_text_summary_names_the_verdict(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["power", "--robot", "omr4", "-o", str(tmp_path), "--target-speed", "1.5",
                 "--target-accel", "0.8", *COARSE])
    text = capsys.readouterr().out
    assert code == 0
    assert "feasible in every direction" in text
    assert "gear input speed" in text and "margin" in text


def test_bad_robot_file_exits_2_with_one_line(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("format: omnical-robot/1\nwheels: 3\n")
    assert main(["power", "--robot", str(bad), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("omnical: error:") and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("extra", [["--speed-step", "0"], ["--direction-step", "400"],
                                   ["--target-speed", "nan"]])
def test_bad_options_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                            extra: list[str]) -> None:
    assert main(["power", "--robot", "omr4", "-o", str(tmp_path / "o"), *extra]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_output_that_is_a_file_exits_2(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["power", "--robot", "omr4", "-o", str(f), *COARSE]) == 2


def test_real_subprocess(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "calib.cli.main", "power", "--robot", "omr4", "-o",
         str(tmp_path), *COARSE],
        capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "NOT feasible" in proc.stdout
    assert (tmp_path / PNG_NAME).is_file() and (tmp_path / CSV_NAME).is_file()
