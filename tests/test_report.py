"""calib.report: the identifiability table's text and the report folder written from a fit."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from calib.evaluate import dead_reckon_run, track_errors
from calib.report import identifiability_markdown, write_report
from calib.robot import Robot
from sim import draw_truth, exciting, simulate_run

ROWS = [{"parameter": "skew_1", "std_natural_units": 0.0123},
        {"parameter": "arm", "std_natural_units": 2.5}]


def _strict(text: str) -> object:
    def refuse(name: str) -> None:
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("fit", [{}, {"condition_number": None}, {"condition_number": "?"}],
                         ids=["missing", "null", "text"])
def test_a_missing_condition_number_is_written_as_na(fit: dict) -> None:
    text = identifiability_markdown({"fit": fit}, ROWS)
    assert "Condition number (natural units): n/a\n" in text
    assert identifiability_markdown({}, ROWS) == identifiability_markdown({"fit": {}}, ROWS)


def test_table_condition_number_and_findings() -> None:
    fit = {"condition_number": 12345.6,
           "weak_directions": ["arm against the mean skew (1.8 natural units)"],
           "notes": ["too little rotation"], "downweighted_runs": ["run-03"],
           "outliers": {"run-03": {"odometry_outliers": 4, "odometry_spans_s": [[1.0, 1.5]],
                                   "mocap_outliers": 2}}}
    lines = identifiability_markdown({"fit": fit}, ROWS).splitlines()
    assert lines[:6] == ["# Identifiability", "", "| parameter | std (natural units) |",
                         "|---|---|", "| skew_1 | 0.0123 |", "| arm | 2.5 |"]
    assert "Condition number (natural units): 1.23e+04" in lines
    assert "- weakly observable: arm against the mean skew (1.8 natural units)" in lines
    assert "- note: too little rotation" in lines
    assert "- down-weighted run (inconsistent with the others): run-03" in lines
    assert lines[-1] == "| run-03 | 4 | 1.00-1.50 | 2 |"
    quiet = identifiability_markdown({"fit": {"condition_number": 3.0}}, ROWS)
    assert "weakly" not in quiet and "robust loss" not in quiet


def test_report_of_a_fit_without_condition_number(tmp_path) -> None:
    rng = np.random.default_rng(5)
    nominal = Robot.nominal_omr4()
    truth = draw_truth(nominal, rng)
    logs = [simulate_run(nominal, truth, exciting(rng, 12.0), 12.0, rng, name=f"r{i}").log
            for i in range(2)]
    summary = {"format": "omnical-calibration/1", "fit": {"cost": math.nan}}
    written = write_report(tmp_path / "rep", logs, nominal, truth.robot, summary, ROWS)
    assert [p.name for p in written] == ["trajectories.png", "residuals.png", "run_errors.png",
                                         "identifiability.md", "summary.json"]
    assert all(p.parent == tmp_path / "rep" and p.stat().st_size > 0 for p in written)
    assert "Condition number (natural units): n/a" in written[3].read_text()
    doc = _strict(written[4].read_text())
    assert isinstance(doc, dict)
    assert doc["format"] == "omnical-calibration/1" and doc["fit"] == {"cost": None}
    for row, log in zip(doc["per_run"], logs, strict=True):
        for label, robot in (("nominal", nominal), ("calibrated", truth.robot)):
            expected = track_errors(log.name, *dead_reckon_run(log, robot)).as_dict()
            assert row[label] == expected  # the same computation, through JSON
        assert row["calibrated"]["final_position_m"] < row["nominal"]["final_position_m"]
