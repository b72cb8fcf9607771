"""calib.report: the identifiability table's text and the report folder written from a fit."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from calib.estimate import EstimationOptions, calibrate
from calib.evaluate import dead_reckon_run, track_errors
from calib.html import Figure, Section, Table, format_with_std, read_page
from calib.report import (
    PARAMETER_CAPTION,
    identifiability_markdown,
    pyplot,
    save_png,
    write_report,
)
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
                                         "identifiability.md", "summary.json", "index.html"]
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


def _cell(text: str) -> float:
    return math.nan if text == "n/a" else float(text)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A real per-wheel fit of two short runs and its report folder (with an extra section)."""
    rng = np.random.default_rng(11)
    nominal = Robot.nominal_omr4()
    truth = draw_truth(nominal, rng)
    logs = [simulate_run(nominal, truth, exciting(rng, 15.0), 15.0, rng, name=f"run-{i}").log
            for i in range(2)]
    result = calibrate(logs, nominal, EstimationOptions(model="per-wheel"), "graph")
    folder = tmp_path_factory.mktemp("report")
    (folder / "extra").mkdir()
    save_png(pyplot().figure(), folder / "extra" / "x.png")
    extra = Section("Held out", [Table(("k", "v"), [("answer", 42)], "Extra"),
                                 Figure("extra/x.png", "extra plot")])
    summary = result.calibration.to_dict()
    written = write_report(folder, logs, nominal, result.calibration.robot, summary,
                           result.identifiability.table(), extra_sections=[extra])
    return folder, summary, written, result


def test_index_shows_the_calibration(fitted) -> None:
    folder, summary, written, result = fitted
    assert written[-1] == folder / "index.html"
    page = read_page((folder / "index.html").read_text(encoding="utf-8"))
    # The plots first, then the parameters a person came for.
    assert page.headings == ["Calibration of omr4", "Plots", "Parameters", "Fit summary",
                             "Identifiability", "Runs", "Held out", "Files"]
    # Every picture and link is a file of the folder; nothing points outside it.
    assert page.images == ["trajectories.png", "run_errors.png", "residuals.png", "extra/x.png"]
    assert page.links == ["summary.json", "identifiability.md"]
    for ref in page.images + page.links:
        assert (folder / ref).is_file() and (folder / ref).stat().st_size > 0
    text = (folder / "index.html").read_text(encoding="utf-8")
    assert "http:" not in text and "https:" not in text and "script" not in page.tags

    params = page.table(PARAMETER_CAPTION)
    assert params[0] == ["wheel", "skew (deg)", "radius (mm)", "arm L (mm)",
                         "nominal skew (deg)", "nominal radius (mm)", "nominal L (mm)"]
    assert len(params) == 4
    for row, wheel in zip(params[1:], summary["wheels"], strict=True):
        assert row[0] == wheel["name"]
        # Each value ± its std, rounded to the std (units in the headers, not the cells).
        std = wheel["std"]
        assert row[1:4] == [format_with_std(wheel["skew_deg"], std["skew_deg"]),
                            format_with_std(wheel["radius_m"] * 1e3, std["radius_m"] * 1e3),
                            format_with_std(wheel["arm_m"] * 1e3, std["arm_m"] * 1e3)]
        for cell, value, s in zip(row[1:4], (wheel["skew_deg"], wheel["radius_m"] * 1e3,
                                             wheel["arm_m"] * 1e3),
                                  (std["skew_deg"], std["radius_m"] * 1e3, std["arm_m"] * 1e3),
                                  strict=True):
            shown, shown_std = (float(x) for x in cell.split(" ± "))
            assert abs(shown - value) <= 0.5 * shown_std and shown_std == pytest.approx(s,
                                                                                      rel=0.26)
        assert [float(c) for c in row[4:]] == [0.0, 40.0, 200.0]  # the nominal OMR IV

    fit = dict(page.table("Fit")[1:])
    assert fit["estimator"] == "graph" and fit["runs"] == "2" and fit["converged"] == "yes"
    assert float(fit["cost"]) == pytest.approx(summary["fit"]["cost"], rel=1e-5)
    assert float(fit["condition_number"]) == pytest.approx(summary["fit"]["condition_number"],
                                                           rel=1e-5)

    ident = page.table("Standard deviation in natural units (above 1: not determined)")
    table = result.identifiability.table()
    assert [r[0] for r in ident[1:]] == [r["parameter"] for r in table]
    np.testing.assert_allclose([float(r[1]) for r in ident[1:]],
                               [r["std_natural_units"] for r in table], rtol=1e-5)


def test_index_run_table_matches_summary_json(fitted) -> None:
    folder, _, _, _ = fitted
    page = read_page((folder / "index.html").read_text(encoding="utf-8"))
    per_run = _strict((folder / "summary.json").read_text())["per_run"]  # type: ignore[index]
    runs = page.table("Dead-reckoning error per run (from the first ground-truth pose)")
    assert runs[0][0] == "run" and len(runs) == 1 + len(per_run)
    for row, doc in zip(runs[1:], per_run, strict=True):
        assert row[0] == doc["nominal"]["name"]
        want = [doc["nominal"]["duration_s"], doc["nominal"]["path_length_m"],
                doc["nominal"]["final_position_m"], doc["calibrated"]["final_position_m"],
                doc["nominal"]["max_position_m"], doc["calibrated"]["max_position_m"],
                doc["nominal"]["final_heading_deg"], doc["calibrated"]["final_heading_deg"],
                doc["calibrated"]["ape_rmse_m"]]
        np.testing.assert_allclose([_cell(c) for c in row[1:]], want, rtol=1e-5)
        assert _cell(row[4]) < _cell(row[3])  # calibrated beats nominal at the end of each run
    means = dict((r[0], r[1:]) for r in page.table("Over the runs")[1:])
    finals = [d["calibrated"]["final_position_m"] for d in per_run]
    assert float(means["mean_final_position_m"][1]) == pytest.approx(np.mean(finals), rel=1e-5)
    assert page.table("Extra") == [["k", "v"], ["answer", "42"]]
