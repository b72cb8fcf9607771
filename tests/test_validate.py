"""``omnical validate``: scenarios, seeds, schedulers, resume, failures, sweeps (tiny batches)."""

from __future__ import annotations

import argparse
import io
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from calib.errors import InputError
from calib.html import read_page
from sim.cli.validate import register
from sim.validation import (
    BATCH_FILE,
    SCENARIO_DIR,
    BatchProgress,
    Scenario,
    Task,
    code_fingerprint,
    load_scenario,
    parse_scheduler,
    parse_sweep_option,
    prepare_results_dir,
    read_table,
    robot_seed,
    run_task,
    run_validation,
    scenario_names,
    timing_column,
)

#: A tiny scenario: 10 s calibration runs, 5 s held out (about 2 s a robot).
TINY = replace(load_scenario("standard"), name="tiny", duration_s=10.0, held_out_s=5.0)


def table_without_timings(path: Path) -> dict[str, list[Any]]:
    """A results file's columns except the wall-clock timings."""
    return {c: v for c, v in read_table(path).items() if not timing_column(c)}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="omnical")
    register(p.add_subparsers(dest="command"))
    return p


# ---------------------------------------------------------------------------- scenarios
def test_bundled_scenarios_load_and_differ_from_standard_as_named() -> None:
    assert set(scenario_names()) == {"standard", "noisy-mocap", "heavy-slip", "short-runs",
                                     "large-skews", "marker-offset", "real-like"}
    std = load_scenario("standard")
    assert std == Scenario(name="standard", description=std.description)
    assert load_scenario("noisy-mocap").mocap_noise_mm > std.mocap_noise_mm
    assert load_scenario("heavy-slip").slip_burst_rate_hz > 0
    assert load_scenario("short-runs").duration_s < std.duration_s
    assert load_scenario("large-skews").skew_max_deg > std.skew_max_deg
    mo = load_scenario("marker-offset")
    assert mo.marker_offset_mm > 0 and mo.estimate_marker
    rl = load_scenario("real-like")
    assert rl.wheel_walk > 0 and rl.encoder_jitter_ms > 0 and rl.estimate_noise
    assert rl.mocap_rate_hz < std.mocap_rate_hz
    assert load_scenario(SCENARIO_DIR / "standard.yaml") == std


@pytest.mark.parametrize(("text", "message"), [
    ("duration: 10\n", "did you mean 'duration_s'"),
    ("duration_s: -1\n", "duration_s must be > 0"),
    ("duration_s: .nan\n", "finite"),
    ("duration_s: ten\n", "finite number"),
    ("models: shared\n", "list of model names"),
    ("models: [shared, shared]\n", "distinct"),
    ("truth_model: per-wheel\n", "per-wheel truth"),
    ("trajectory: zigzag\n", "trajectory must be one of"),
    ("estimator: magic\n", "estimator must be one of"),
    ("sweep: {parameter: wind, values: [1]}\n", "sweep parameter must be one of"),
    ("sweep: {parameter: run_length, values: []}\n", "non-empty list"),
    ("sweep: {parameter: run_length, values: [10, -5]}\n", "duration_s must be > 0"),
    ("skew_max_deg: 50\n", "below 45"),
    ("- a list\n", "mapping of fields"),
    ("a: [unclosed\n", "not valid YAML"),
])
def test_bad_scenario_files_are_refused_with_the_field(tmp_path: Path, text: str,
                                                       message: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(InputError, match=message):
        load_scenario(f)


def test_unknown_scenario_name_lists_the_bundled_ones() -> None:
    with pytest.raises(InputError, match="bundled scenarios: heavy-slip"):
        load_scenario("no-such-scenario")


def test_sweep_in_a_file_and_on_the_command_line(tmp_path: Path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text("name: s\nsweep: {parameter: mocap_noise, values: [0.5, 2]}\n")
    sc = load_scenario(f)
    assert [(v, p.mocap_noise_mm) for v, p in sc.points] == [(0.5, 0.5), (2.0, 2.0)]
    assert parse_sweep_option("run_length=30,60,120") == ("run_length", (30.0, 60.0, 120.0))
    for bad in ("run_length", "wind=1,2", "slip=a,b", "slip="):
        with pytest.raises(InputError, match="--sweep"):
            parse_sweep_option(bad)
    assert sc.with_sweep("skew_size", [1, 5]).points[1][1].skew_max_deg == 5.0


def test_scheduler_option() -> None:
    assert parse_scheduler("local:3") == ("local", 3)
    assert parse_scheduler("tcp://10.0.0.2:8786") == ("address", "tcp://10.0.0.2:8786")
    for bad in ("local:0", "local:x", "cluster", "tcp://"):
        with pytest.raises(InputError, match="--scheduler"):
            parse_scheduler(bad)


# ---------------------------------------------------------------------------- seeds
def test_robot_seed_is_the_spawned_child_whatever_the_batch_size() -> None:
    kids = np.random.SeedSequence(11).spawn(5)
    for i in (0, 4):
        assert (robot_seed(11, i).generate_state(4) == kids[i].generate_state(4)).all()


def test_same_seed_same_rows_whatever_the_workers_or_the_scheduler(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    runs = {}
    runs["in-process"] = run_validation(TINY, 2, 7, tmp_path / "w1", workers=1, quiet=True)
    runs["pool"] = run_validation(TINY, 2, 7, tmp_path / "w2", workers=2, quiet=True)
    runs["local"] = run_validation(TINY, 2, 7, tmp_path / "lc", scheduler="local:2", quiet=True)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        runs["address"] = run_validation(TINY, 2, 7, tmp_path / "ad",
                                         scheduler=cluster.scheduler_address, quiet=True)
    tables = {k: table_without_timings(r.table) for k, r in runs.items()}
    ref = tables.pop("in-process")
    assert ref["robot"] == [0, 1]
    for name, t in tables.items():
        assert t == ref, name
    # another seed gives other robots
    other = run_validation(TINY, 1, 8, tmp_path / "s8", workers=1, quiet=True)
    assert table_without_timings(other.table)["true_skew_1"][0] != ref["true_skew_1"][0]


# ---------------------------------------------------------------------------- resume
def test_resume_refuses_rows_of_another_version_of_the_code(tmp_path: Path) -> None:
    """The folder records a fingerprint of calib's and sim's source; a batch started by other
    code (or by an omnical that did not record it) is not resumed into."""
    out = tmp_path / "batch"
    assert prepare_results_dir(out, TINY, 3, False) == set()
    record = json.loads((out / BATCH_FILE).read_text())
    assert record["code"] == code_fingerprint() and len(record["code"]) == 16
    (out / "robots" / "p0000-r00000.json").write_text("{}")
    assert prepare_results_dir(out, TINY, 3, True) == {"p0000-r00000.json"}
    for stored, said in (("0123456789abcdef", "the batch's 0123456789abcdef"),
                         (None, "an older omnical that did not record it")):
        record["code"] = stored
        (out / BATCH_FILE).write_text(json.dumps(record))
        with pytest.raises(InputError, match="another version of omnical") as info:
            prepare_results_dir(out, TINY, 3, True)
        assert said in str(info.value) and "start a new results folder" in str(info.value)


class Interrupted(Exception):
    """Raised from inside the batch loop to kill it midway."""


def test_interrupted_batch_resumes_to_the_uninterrupted_result(tmp_path: Path) -> None:
    full = run_validation(TINY, 4, 3, tmp_path / "full", workers=1, quiet=True)
    seen: list[int] = []

    def stop_after_two(task: Task, row: dict[str, Any]) -> None:
        seen.append(task.robot)
        if len(seen) == 2:
            raise Interrupted

    part = tmp_path / "part"
    with pytest.raises(Interrupted):
        run_validation(TINY, 4, 3, part, workers=1, quiet=True, on_row=stop_after_two)
    assert len(list((part / "robots").glob("*.json"))) == 2
    assert not (part / "results.parquet").exists()
    with pytest.raises(InputError, match="pass --resume"):
        run_validation(TINY, 4, 3, part, workers=1, quiet=True)
    with pytest.raises(InputError, match="seed 4, but the batch was started with seed 3"):
        run_validation(TINY, 4, 4, part, workers=1, resume=True, quiet=True)
    with pytest.raises(InputError, match="differs in duration_s"):
        run_validation(replace(TINY, duration_s=11.0), 4, 3, part, workers=1, resume=True,
                       quiet=True)
    done: list[int] = []
    resumed = run_validation(TINY, 4, 3, part, workers=2, resume=True, quiet=True,
                             on_row=lambda task, row: done.append(task.robot))
    assert sorted(done) == [2, 3] and resumed.computed == 2 and resumed.resumed == 2
    assert table_without_timings(resumed.table) == table_without_timings(full.table)
    a = pd.read_parquet(full.table).drop(columns=[c for c in pd.read_parquet(full.table)
                                                  if timing_column(c)])
    b = pd.read_parquet(resumed.table).drop(columns=[c for c in pd.read_parquet(full.table)
                                                     if timing_column(c)])
    pd.testing.assert_frame_equal(a, b)


# ---------------------------------------------------------------------------- failures
def test_a_robot_whose_calibration_fails_is_recorded_with_its_reason(tmp_path: Path) -> None:
    still = replace(TINY, name="still", trajectory="still")
    row = run_task(Task(0, None, still, 0), 1)
    for m in ("shared", "per_wheel"):
        assert row[f"{m}_status"] == "failed"
        assert "EstimateUnreliable" in row[f"{m}_reason"] and "rotation" in row[f"{m}_reason"]
        assert math.isnan(row[f"{m}_err_skew_1"])
    assert row["dr_final_nominal_m"] > 0 and math.isnan(row["dr_final_shared_m"])
    res = run_validation(still, 2, 1, tmp_path / "r", workers=1, quiet=True)
    s = res.summary["points"][0]["models"]["shared"]
    assert (s["robots"], s["ok"], s["failed"]) == (2, 0, 2)
    assert "rotation" in s["reasons"][0]
    df = pd.read_parquet(res.table)
    assert list(df["shared_status"]) == ["failed", "failed"]
    assert df["shared_err_skew_1"].isna().all()


# ---------------------------------------------------------------------------- the command
def test_command_writes_table_summary_plots_and_page(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    sc = tmp_path / "tiny.yaml"
    sc.write_text("name: tiny\nduration_s: 10\nheld_out_s: 5\n")
    out = tmp_path / "res"
    args = parser().parse_args(["validate", "--scenario", str(sc), "--robots", "3", "--seed",
                                "5", "--workers", "1", "-o", str(out), "--json"])
    assert args.func(args) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert "robots computed" in captured.err and "coverage" in captured.err
    assert doc["robots"] == 3 and doc["computed"] == 3
    shared = doc["points"][0]["models"]["shared"]["parameters"]
    assert set(shared) == {"skew_1", "skew_2", "skew_3", "radius", "arm"}
    for v in shared.values():
        assert 0.2 < v["rmse_over_crb"] < 5 and 0 <= v["coverage_95"] <= 1
    odo = doc["points"][0]["odometry"]
    assert odo["dr_final_improvement"]["true"] > 1  # the true robot beats the nominal one
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 3 and df["shared_status"].eq("ok").all()
    assert (df["seconds_total"] > 0).all()
    assert json.loads((out / "summary.json").read_text()) == {
        k: v for k, v in doc.items() if k not in ("results_dir", "files", "computed", "resumed")}
    page = read_page((out / "index.html").read_text())
    assert {"bound.png", "normalised.png", "odometry.png"} <= set(page.images)
    assert "results.parquet" in page.links
    for img in page.images:
        assert (out / img).stat().st_size > 1000
    # a second run into the same folder is refused, with --resume nothing is recomputed
    with pytest.raises(InputError, match="not empty"):
        args.func(args)
    again = parser().parse_args(["validate", "--scenario", str(sc), "--robots", "3", "--seed",
                                 "5", "--workers", "1", "-o", str(out), "--json", "--resume",
                                 "--quiet"])
    assert again.func(again) == 0
    assert json.loads(capsys.readouterr().out)["computed"] == 0


def test_command_refuses_bad_options(tmp_path: Path) -> None:
    p = parser()
    with pytest.raises(InputError, match="--robots must be a positive integer"):
        p.parse_args(["validate", "--robots", "0", "--seed", "1", "-o", str(tmp_path / "x")])
    with pytest.raises(SystemExit):
        p.parse_args(["validate", "--robots", "1", "--seed", "1", "--workers", "2",
                      "--scheduler", "local:2", "-o", str(tmp_path / "x")])
    args = p.parse_args(["validate", "--robots", "1", "--seed", "1", "--scheduler", "nowhere",
                         "-o", str(tmp_path / "x")])
    with pytest.raises(InputError, match="--scheduler"):
        args.func(args)
    args = p.parse_args(["validate", "--robots", "1", "--seed", "1", "--sweep", "wind=1",
                         "-o", str(tmp_path / "x")])
    with pytest.raises(InputError, match="--sweep"):
        args.func(args)
    args = p.parse_args(["validate", "--robots", "1", "--seed", "1",
                         "-o", str(tmp_path / "missing" / "x")])
    with pytest.raises(InputError, match="does not exist"):
        args.func(args)
    assert not (tmp_path / "x").exists()


def test_sweep_writes_one_point_per_value_and_its_plot(tmp_path: Path) -> None:
    sc = TINY.with_sweep("run_length", [8.0, 16.0])
    res = run_validation(sc, 2, 2, tmp_path / "sw", workers=1, quiet=True)
    pts = res.summary["points"]
    assert [p["sweep_value"] for p in pts] == [8.0, 16.0]
    assert res.summary["sweep_parameter"] == "run_length"
    # the bound shrinks with the run length
    short, long_ = (p["models"]["shared"]["parameters"]["arm"]["crb"] for p in pts)
    assert long_ < short
    assert (tmp_path / "sw" / "sweep_run_length.png").stat().st_size > 1000
    page = read_page((tmp_path / "sw" / "index.html").read_text())
    assert "sweep_run_length.png" in page.images
    df = pd.read_parquet(res.table)
    assert list(df["sweep_value"]) == [8.0, 8.0, 16.0, 16.0]
    # the same robots at every point (common random numbers)
    assert df["true_skew_1"].iloc[0] == df["true_skew_1"].iloc[2]


def test_progress_bar_counts_and_estimates_time_left() -> None:
    s = io.StringIO()
    bar = BatchProgress(20, done=10, stream=s)
    for _ in range(4):
        bar.advance()
    bar.advance(failed=True)
    text = s.getvalue().splitlines()
    assert text[-1].startswith("validate: [")
    assert "15/20 robots, 1 failed" in text[-1] and "s/robot, about" in text[-1]
    assert "left" in text[-1]
    quiet = io.StringIO()
    BatchProgress(3, stream=quiet, quiet=True).advance()
    assert quiet.getvalue() == ""
