"""CSV + TUM logs: parsing, counter unwrapping, ground-truth lookup, round trips."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from calib.errors import InputError, LogFormatError, WheelMismatchError
from calib.io import read_log, read_tum, write_log, write_tum
from calib.io.counters import unwrap_counter
from calib.io.detect import log_footprint
from calib.io.text import first_line, parse_time_ns, split_rows, text_lines
from calib.robot import Robot
from calib.runlog import RunLog
from sim.sensors import unwrap_counter as sim_unwrap_counter
from sim.sensors import wrap_counter


def write_encoders(folder: Path, names: list[str], t: list[str], ticks: np.ndarray) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lines = [",".join(["t", *names])]
    lines += [",".join([s, *(str(int(v)) for v in row)]) for s, row in zip(t, ticks, strict=True)]
    path = folder / "encoders.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_reads_encoders_and_tum_beside_them(tmp_path: Path) -> None:
    ticks = np.array([[0, 0, 0], [3, -2, 7], [10, -9, 15]])
    write_encoders(tmp_path / "run1", ["wheel_1", "wheel_2", "wheel_3"],
                   ["0.0", "0.01", "0.02"], ticks)
    (tmp_path / "run1" / "traj.tum").write_text(
        "# t x y z qx qy qz qw\n"
        "\n"
        "0.005 1.0 2.0 0.5 0 0 0 1\n"
        "0.015 1.5 2.5 0.5 0 0 0.7071067811865476 0.7071067811865476\n"
        "# a comment in the middle\n"
        "0.025 2.0 3.0 0.5 0 0 1 0\n"
        "0.035 2.0 3.0 0.5 0 0 0.7071067811865476 -0.7071067811865476\n"
    )
    run = read_log(tmp_path / "run1")
    assert run.name == "run1"
    assert run.meta["format"] == "csv"
    assert run.ticks_per_rev is None
    np.testing.assert_array_equal(run.ticks, ticks)
    np.testing.assert_array_equal(run.enc_t, [0.0, 0.01, 0.02])
    np.testing.assert_array_equal(run.gt_t, [0.005, 0.015, 0.025, 0.035])
    np.testing.assert_array_equal(run.gt_pose[:, :2], [[1, 2], [1.5, 2.5], [2, 3], [2, 3]])
    # continuous yaw: 0, pi/2, pi, 3pi/2 (not -pi/2)
    np.testing.assert_allclose(run.gt_pose[:, 2], np.pi / 2 * np.arange(4), atol=1e-15)
    assert read_log(tmp_path / "run1" / "encoders.csv").name == "run1"


def test_explicit_ground_truth_and_several_tum_files(tmp_path: Path) -> None:
    write_encoders(tmp_path, ["a", "b", "c"], ["1", "2"], np.zeros((2, 3)))
    for name in ("x.tum", "y.tum"):
        (tmp_path / name).write_text("1.5 0 0 0 0 0 0 1\n")
    with pytest.raises(LogFormatError, match=r"several TUM files \['x.tum', 'y.tum'\]"):
        read_log(tmp_path)
    run = read_log(tmp_path, ground_truth=tmp_path / "y.tum")
    assert run.gt_t.tolist() == [1.5]


def test_time_parsing_is_exact_to_the_nanosecond() -> None:
    assert parse_time_ns("1734000000.123456789", "x") == 1_734_000_000_123_456_789
    assert parse_time_ns("0.0399999999999636", "x") == 40_000_000
    assert parse_time_ns("1.000000004999999970e+00", "x") == 1_000_000_005
    assert parse_time_ns("-0.5", "x") == -500_000_000


@pytest.mark.parametrize("bits", [16, 32])
@pytest.mark.parametrize("signed", [True, False])
def test_counter_unwrapping(bits: int, signed: bool, rng: np.random.Generator) -> None:
    # drifting counters that cross the wrap point: upwards in wheels 1 and 3, downwards in 2
    full, half = 2**bits, 2 ** (bits - 1)
    top, bottom = (half, -half) if signed else (full, 0)
    walk = np.cumsum(rng.integers(0, 2000, (400, 3)), axis=0)
    true = top - 5000 + walk
    true[:, 1] = bottom + 5000 - walk[:, 1]
    raw = (true + half) % full - half if signed else true % full
    assert (np.abs(np.diff(raw, axis=0)).max(axis=0) > half).all()  # every wheel wraps
    out = unwrap_counter(raw, bits)
    np.testing.assert_array_equal(out - out[0], true - true[0])
    with pytest.raises(LogFormatError, match=f"--counter-bits {bits}"):
        unwrap_counter(raw, None)


def test_big_steps_of_a_wide_counter_are_no_wrap() -> None:
    raw = np.array([[0], [40_000], [2**33]])  # beyond 16 and 32 bits: values out of range
    np.testing.assert_array_equal(unwrap_counter(raw, None), raw)


@pytest.mark.parametrize("bits", [16, 32])
def test_unwrap_inverts_the_simulated_register_for_any_shape(bits: int,
                                                              rng: np.random.Generator) -> None:
    # sim.sensors.unwrap_counter is this function, so the simulator's register round trips
    assert sim_unwrap_counter is unwrap_counter
    ticks = np.cumsum(rng.integers(-9000, 9000, (300, 2, 3)), axis=0) * (2 ** (bits - 16))
    assert np.abs(ticks).max() > 2**bits  # wraps several times
    for signed in (False, True):
        raw = wrap_counter(ticks, bits, signed=signed)
        out = unwrap_counter(raw, bits)
        assert out.shape == ticks.shape and out.dtype == np.int64
        np.testing.assert_array_equal(out - out[0], ticks - ticks[0])
        np.testing.assert_array_equal(unwrap_counter(raw[:, 0, 1], bits),
                                      out[:, 0, 1])  # 1-D: one wheel
    np.testing.assert_array_equal(unwrap_counter(np.array([[5, 6]]), 16), [[5, 6]])


def test_unwrap_rejects_other_widths_and_out_of_range_values() -> None:
    raw = np.array([[0], [1]])
    for bits in (8, 64):
        with pytest.raises(InputError, match="counter_bits must be 16 or 32"):
            unwrap_counter(raw, bits)
    with pytest.raises(LogFormatError, match=r"tick value 70000 at row 2 is outside a 16-bit"):
        unwrap_counter(np.array([[0], [70000]]), 16, "run.csv")


def test_unwrapped_csv_run(tmp_path: Path) -> None:
    t = [f"{0.01 * i:.2f}" for i in range(4)]
    raw = np.array([[65530, 10, 0], [65535, 5, 0], [4, 65534, 0], [20, 65520, 1]])
    write_encoders(tmp_path, ["w1", "w2", "w3"], t, raw)
    run = read_log(tmp_path, counter_bits=16)
    np.testing.assert_array_equal(run.ticks[:, 0], [65530, 65535, 65540, 65556])
    np.testing.assert_array_equal(run.ticks[:, 1], [10, 5, -2, -16])
    assert "no ground-truth" in run.meta["warnings"][0]


def test_positional_and_named_columns_with_a_robot(tmp_path: Path) -> None:
    robot = Robot.nominal_omr4()
    ticks = np.array([[1, 2, 3], [4, 5, 6]])
    write_encoders(tmp_path / "pos", ["ticks1", "ticks2", "ticks3"], ["0", "1"], ticks)
    run = read_log(tmp_path / "pos", robot)
    assert run.wheel_names == robot.wheel_names
    assert run.ticks_per_rev == robot.ticks_per_rev
    np.testing.assert_array_equal(run.ticks, ticks)
    write_encoders(tmp_path / "named", ["wheel_3", "wheel_1", "wheel_2"], ["0", "1"], ticks)
    run = read_log(tmp_path / "named", robot)
    np.testing.assert_array_equal(run.ticks, ticks[:, [1, 2, 0]])
    write_encoders(tmp_path / "bad", ["left", "wheel_1", "wheel_2"], ["0", "1"], ticks)
    with pytest.raises(WheelMismatchError, match=r"\['wheel_3'\] of the robot are not in the log"):
        read_log(tmp_path / "bad", robot)


def test_write_tum_reads_back(tmp_path: Path, rng: np.random.Generator) -> None:
    t = np.cumsum(rng.uniform(0.001, 0.1, 40))
    pose = np.column_stack([rng.normal(size=(40, 2)), np.cumsum(rng.normal(0, 1.0, 40))])
    pose[:, 2] -= 2 * np.pi * np.round(pose[0, 2] / (2 * np.pi))
    path = write_tum(tmp_path / "p.tum", t, pose)
    t2, p2 = read_tum(path)
    np.testing.assert_allclose(t2, t, rtol=0, atol=5e-10)
    np.testing.assert_array_equal(p2[:, :2], pose[:, :2])
    np.testing.assert_allclose(p2[:, 2], pose[:, 2], atol=1e-12)
    assert np.loadtxt(path).shape == (40, 8)  # plain TUM for evo & co


@st.composite
def csv_runs(draw: st.DrawFn) -> RunLog:
    n = draw(st.integers(1, 20))
    m = draw(st.integers(0, 10))
    k = draw(st.integers(0, 10))
    origin = draw(st.sampled_from([0, 1_734_000_000 * 10**9]))

    def stamps(count: int) -> np.ndarray:
        steps = draw(st.lists(st.integers(1, 10**8), min_size=count, max_size=count))
        return np.cumsum(steps, dtype=np.int64) / 1e9

    ticks = np.array(draw(st.lists(st.lists(st.integers(-2**50, 2**50), min_size=3,
                                            max_size=3), min_size=n, max_size=n)), float)
    finite = st.floats(-1e9, 1e9, allow_nan=False)
    gt = np.array(draw(st.lists(st.tuples(finite, finite, st.floats(-3.1, 3.1)), min_size=m,
                                max_size=m)), float).reshape(m, 3)
    gt[:, 2] = np.unwrap(gt[:, 2]) if m else gt[:, 2]
    gyro = np.array(draw(st.lists(finite, min_size=k, max_size=k)), float)
    meta = {"time_origin_ns": origin} if origin else {}
    return RunLog("p", ("a", "b", "c"), stamps(n), ticks, 2048.0, stamps(m), gt, stamps(k),
                  gyro, meta=meta)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(run=csv_runs())
def test_csv_round_trip_property(run: RunLog) -> None:
    with tempfile.TemporaryDirectory() as d:
        files = write_log(Path(d) / "out", run)
        assert {f.name for f in files} >= {"encoders.csv", "omnical.json"}
        back = read_log(Path(d) / "out")
    assert back.name == "p" and back.ticks_per_rev == 2048
    assert back.meta.get("time_origin_ns", 0) == run.meta.get("time_origin_ns", 0)
    np.testing.assert_array_equal(back.ticks, run.ticks)
    np.testing.assert_array_equal(back.enc_t, run.enc_t)
    np.testing.assert_array_equal(back.gt_t, run.gt_t)
    np.testing.assert_array_equal(back.gyro_t, run.gyro_t)
    np.testing.assert_array_equal(back.gyro_z, run.gyro_z)
    np.testing.assert_array_equal(back.gt_pose[:, :2], run.gt_pose[:, :2])
    np.testing.assert_allclose(back.gt_pose[:, 2], run.gt_pose[:, 2], rtol=0, atol=1e-12)


@pytest.mark.parametrize("out", ["run", "run.mcap"])
def test_free_form_meta_persists_as_json_types(tmp_path: Path, out: str) -> None:
    meta = {"arr": np.arange(3), "scalar": np.float32(0.25), "path": tmp_path / "x.yaml",
            "pair": (1, np.int64(2)), "gap": float("nan"), "odd": {1, 2},
            "warnings": ["derived: not persisted"], "counter_bits": 16}
    run = RunLog("m", ("a", "b", "c"), [0.0, 0.1], [[0, 0, 0], [1, 2, 3]], 2048.0, meta=meta)
    write_log(tmp_path / out, run)
    back = read_log(tmp_path / out).meta
    assert back["arr"] == [0, 1, 2] and back["scalar"] == 0.25 and back["pair"] == [1, 2]
    assert back["path"] == str(tmp_path / "x.yaml") and back["odd"] == "{1, 2}"
    assert np.isnan(back["gap"])
    assert "derived: not persisted" not in back["warnings"] and "counter_bits" not in back


def test_split_rows_skips_blanks_and_comments_and_names_the_line(tmp_path: Path) -> None:
    p = tmp_path / "t.txt"
    p.write_text("# c\n\n 1  2 3\n  # indented comment\n4 5 6\r\n7 8\n", newline="")
    lines = text_lines(p)
    rows = split_rows(p, lines, 3, "rows must have 3 entries", sep=None, comment="#")
    assert next(rows) == (3, ["1", "2", "3"], f"{p}: line 3")
    assert next(rows) == (5, ["4", "5", "6"], f"{p}: line 5")
    with pytest.raises(LogFormatError, match=r"rows must have 3 entries, got 2 at line 6$"):
        next(rows)
    assert first_line(text_lines(p)) == (1, "# c")
    assert first_line(iter([(1, " "), (2, "")])) is None


# ---------------------------------------------------------------- boundaries of the text readers
def test_byte_order_marks_are_skipped(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "encoders.csv").write_bytes(b"\xef\xbb\xbft,a,b,c\n0,0,0,0\n0.01,1,2,3\n")
    (folder / "groundtruth.tum").write_bytes(b"\xef\xbb\xbf0 1 2 0 0 0 0 1\n")
    (folder / "imu.csv").write_bytes(b"\xef\xbb\xbft,gyro_z\n0,0.5\n")
    (folder / "omnical.json").write_bytes(b'\xef\xbb\xbf{"name": "bom", "ticks_per_rev": 100}')
    run = read_log(folder)
    assert run.wheel_names == ("a", "b", "c") and run.name == "bom"
    assert run.gt_pose[0, 0] == 1.0 and run.gyro_z[0] == 0.5 and run.ticks_per_rev == 100


@pytest.mark.parametrize(("row", "message"), [
    ("1e30,1,2,3", r"time 1e30 s is out of range .* milliseconds"),
    ("9000000001,1,2,3", r"time 9000000001 s is out of range"),
    ("0.01,9007199254740993,2,3", r"tick count 9007199254740993 is out of range"),
    ("0.01,-1e16,2,3", r"tick count -1e16 is out of range"),
    ("0.01," + "9" * 100 + ",2,3", r"tick count 9{37}\.\.\. is out of range"),
])
def test_values_beyond_the_arrays_ranges_are_refused(tmp_path: Path, row: str,
                                                     message: str) -> None:
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "encoders.csv").write_text(f"t,a,b,c\n0,0,0,0\n{row}\n")
    with pytest.raises(LogFormatError, match=message):
        read_log(folder)


def test_the_largest_values_still_read(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "encoders.csv").write_text(
        f"t,a,b,c\n0,0,0,0\n8999999999.5,{2**53},{-(2**53)},0\n")
    run = read_log(folder)
    assert run.ticks[1, 0] == 2**53 and run.enc_t[1] == 8999999999.5


def test_log_footprint(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    folder.mkdir()
    for name in ("encoders.csv", "groundtruth.tum", "imu.csv"):
        (folder / name).write_text("")
    assert log_footprint(folder) == ([], [folder])
    assert log_footprint(folder / "encoders.csv") == ([folder / "encoders.csv"], [folder])
    (tmp_path / "a.csv").write_text("")
    (tmp_path / "a.tum").write_text("")
    assert log_footprint(tmp_path / "a.csv") == ([tmp_path / "a.csv", tmp_path / "a.tum",
                                                   tmp_path / "a.tum"], [])
    (tmp_path / "x.mcap").write_bytes(b"")
    assert log_footprint(tmp_path / "x.mcap") == ([tmp_path / "x.mcap"], [])
    assert log_footprint(tmp_path / "missing") == ([], [])
