"""Bad logs: each raises our own exception saying what was expected, and the CLI exits with 2.

Every case builds a broken log in a temporary folder, then (1) :func:`calib.io.read_logs` must
raise the expected :class:`~calib.errors.OmnicalError` subclass with a message matching the
pattern, and (2) ``omnical info`` (and for some cases ``omnical convert``) must return 2 with
exactly one line on stderr and no traceback. One case also runs as a real subprocess.
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from calib.cli.main import main
from calib.errors import (
    InputError,
    LogError,
    LogFormatError,
    MissingTopicError,
    OmnicalError,
    TimestampError,
    WheelMismatchError,
)
from calib.io import read_logs, write_log
from calib.robot import Robot, Wheel
from calib.runlog import RunLog

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types
TPR = 28000
RUN_COLS = "0,0,0,0,0,0,0\n0.04,0.1,0,0.01,1,2,3\n"


# ---------------------------------------------------------------- builders
def _header(ns: int) -> object:
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
        frame_id="")


def _joints(ns: int, names: list[str], ticks: list[float]) -> object:
    return T["sensor_msgs/msg/JointState"](
        header=_header(ns), name=names, position=np.asarray(ticks, float) * 2 * np.pi / TPR,
        velocity=np.zeros(0), effort=np.zeros(0))


def bag(folder: Path, stamps_ns: list[int], *, topic: str = "/joint_states",
        names: tuple[str, ...] = ("wheel_1", "wheel_2", "wheel_3"),
        nan_at: int | None = None) -> Path:
    """A rosbag2 folder written by rosbags (MCAP storage); returns its bare .mcap file.

    Messages are logged in order (log time 1 ms apart); ``stamps_ns`` are their header stamps.
    """
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(topic, "sensor_msgs/msg/JointState", typestore=TS)
        for i, ns in enumerate(stamps_ns):
            ticks = [float(i), 2.0 * i, -float(i)]
            if i == nan_at:
                ticks[1] = float("nan")
            w.write(conn, 10**9 + i * 10**6, TS.serialize_cdr(_joints(ns, list(names), ticks),
                                                               "sensor_msgs/msg/JointState"))
    (mcap,) = folder.glob("*.mcap")
    return mcap


def good_mcap(path: Path) -> Path:
    rng = np.random.default_rng(7)
    n = 3000
    run = RunLog("r", ("wheel_1", "wheel_2", "wheel_3"), np.arange(n) * 0.01,
                 np.cumsum(rng.integers(-9, 9, (n, 3)), axis=0), TPR,
                 np.arange(n) * 0.01 + 0.003, rng.normal(size=(n, 3)))
    return write_log(path, run, Robot.nominal_omr4())[0]


def encoders(folder: Path, text: str, tum: str | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "encoders.csv").write_text(text)
    if tum is not None:
        (folder / "groundtruth.tum").write_text(tum)
    return folder


def robot_file(tmp: Path, robot: Robot) -> Path:
    path = tmp / f"{robot.name}.yaml"
    robot.write(path)
    return path


def four_wheel_robot() -> Robot:
    wheels = tuple(Wheel(f"wheel_{i + 1}", 90.0 * i, 1, 0.05, 0.2) for i in range(4))
    return Robot("four", 4096, wheels)


def renamed_robot() -> Robot:
    base = Robot.nominal_omr4()
    return replace(base, name="renamed", wheels=(
        *base.wheels[:2], replace(base.wheels[2], name="rear")))


def wrap_csv(bits: int) -> str:
    half = 2 ** (bits - 1)
    return f"t,a,b,c\n0,{half - 3},0,0\n0.01,{half - 1},1,0\n0.02,{-half + 2},2,0\n"


@dataclass(frozen=True)
class Case:
    """A broken log: ``build(tmp) -> (path, read_logs kwargs, extra CLI args)``."""

    id: str
    build: Callable[[Path], tuple[Path, dict[str, Any], list[str]]]
    error: type[OmnicalError]
    pattern: str


def _plain(path: Path) -> tuple[Path, dict[str, Any], list[str]]:
    return path, {}, []


def _with_robot(tmp: Path, path: Path, robot: Robot) -> tuple[Path, dict[str, Any], list[str]]:
    return path, {"robot": robot}, ["--robot", str(robot_file(tmp, robot))]


def _truncated(tmp: Path) -> Path:
    p = good_mcap(tmp / "t.mcap")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    return p


def _corrupt_chunk(tmp: Path) -> Path:
    p = good_mcap(tmp / "c.mcap")
    data = bytearray(p.read_bytes())
    mid = len(data) // 3
    data[mid : mid + 64] = bytes(range(64))
    p.write_bytes(bytes(data))
    return p


def _garbage(tmp: Path) -> Path:
    p = tmp / "g.mcap"
    p.write_bytes(np.random.default_rng(3).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    return p


def _empty(name: str) -> Callable[[Path], tuple[Path, dict[str, Any], list[str]]]:
    def build(tmp: Path) -> tuple[Path, dict[str, Any], list[str]]:
        if name == "groundtruth.tum":
            encoders(tmp / "run", "t,a,b,c\n0,0,0,0\n", "")
            return _plain(tmp / "run")
        if name == "encoders.csv":
            return _plain(encoders(tmp / "run", ""))
        p = tmp / name
        p.write_bytes(b"")
        return _plain(p)

    return build


def _optiodom(tmp: Path, run_text: str, *, metadata: bool = True) -> Path:
    folder = tmp / "S1"
    folder.mkdir()
    if metadata:
        (folder / "S1_metadata.csv").write_text(
            "type,omni3\nngear,12\nencRes,1024\nLi,0.195\nDi,0.102,0.102,0.102\nN,1\n")
    (folder / "S1_run-01.csv").write_text(run_text)
    return folder


STEP = 10_000_000
CASES = [
    Case("truncated-mcap", lambda tmp: _plain(_truncated(tmp)), LogFormatError,
         r"truncated MCAP file: no footer.*expected a complete MCAP file"),
    Case("garbage-mcap", lambda tmp: _plain(_garbage(tmp)), LogFormatError,
         r"not an MCAP file.*expected the MCAP magic"),
    Case("corrupt-mcap-chunk", lambda tmp: _plain(_corrupt_chunk(tmp)), LogFormatError,
         r"corrupt mcap log .*expected a readable ROS 2 bag"),
    Case("missing-joints-topic",
         lambda tmp: _plain(bag(tmp / "b", [STEP * i for i in range(3)], topic="/wheels")),
         MissingTopicError,
         r"no topic '/joint_states' \(sensor_msgs/msg/JointState\).*topics found: /wheels "
         r"\(sensor_msgs/msg/JointState, 3 messages\)"),
    Case("missing-requested-pose-topic",
         lambda tmp: (bag(tmp / "b", [STEP * i for i in range(3)]), {"topics": {"pose": "/vicon"}},
                      ["--pose-topic", "/vicon"]),
         MissingTopicError, r"no topic '/vicon'.*topics found: /joint_states"),
    Case("wheel-names-mcap",
         lambda tmp: _with_robot(tmp, bag(tmp / "b", [STEP * i for i in range(3)]),
                                 renamed_robot()),
         WheelMismatchError, r"wheel names \['rear'\] of the robot 'renamed' are not in the "
         r"joint states on /joint_states, which name \['wheel_1', 'wheel_2', 'wheel_3'\]"),
    Case("wheel-names-csv",
         lambda tmp: _with_robot(tmp, encoders(tmp / "run", "t,left,right,back\n0,1,2,3\n"),
                                 Robot.nominal_omr4()),
         WheelMismatchError, r"wheel names \['wheel_1', 'wheel_2', 'wheel_3'\] of the robot "
         r"are not in the log, which has \['left', 'right', 'back'\]"),
    Case("wheel-count-optiodom",
         lambda tmp: _with_robot(tmp, _optiodom(tmp, RUN_COLS), four_wheel_robot()),
         WheelMismatchError, r"the log has 3 wheel columns .* the robot 'four' has 4 wheels"),
    Case("wheel-count-csv",
         lambda tmp: _with_robot(tmp, encoders(tmp / "run", "t,ticks1,ticks2\n0,1,2\n"),
                                 Robot.nominal_omr4()),
         WheelMismatchError, r"the log has 2 wheel columns \['ticks1', 'ticks2'\], the robot "
         r"'omr4' has 3 wheels"),
    Case("nan-csv-ticks",
         lambda tmp: _plain(encoders(tmp / "run", "t,a,b,c\n0,0,0,0\n0.01,1,nan,2\n")),
         LogFormatError, r"line 3: tick count is nan; expected finite numbers"),
    Case("nan-tum",
         lambda tmp: _plain(encoders(tmp / "run", "t,a,b,c\n0,0,0,0\n",
                                     "0 0 0 0 0 0 0 1\n1 NaN 0 0 0 0 0 1\n")),
         LogFormatError, r"groundtruth.tum: line 2: value is NaN; expected finite numbers"),
    Case("nan-mcap-joint",
         lambda tmp: _plain(bag(tmp / "b", [STEP * i for i in range(4)], nan_at=2)),
         LogFormatError, r"encoder value nan at message 3 on /joint_states; expected finite"),
    Case("backwards-csv",
         lambda tmp: _plain(encoders(tmp / "run", "t,a,b,c\n0,0,0,0\n0.02,1,1,1\n0.01,2,2,2\n")),
         TimestampError, r"earlier encoder stamp 0.010000000 s after 0.020000000 s at line 4; "
         r"expected strictly increasing time"),
    Case("backwards-mcap",
         lambda tmp: _plain(bag(tmp / "b", [0, 2 * STEP, STEP, 3 * STEP])),
         TimestampError, r"earlier encoder stamp .* at message 3 on /joint_states"),
    Case("duplicate-mcap",
         lambda tmp: _plain(bag(tmp / "b", [0, STEP, STEP, 3 * STEP])),
         TimestampError, r"duplicate encoder stamp 0.010000000 s .* at message 3 on "
         r"/joint_states; expected strictly increasing time"),
    Case("duplicate-tum",
         lambda tmp: _plain(encoders(tmp / "run", "t,a,b,c\n0,0,0,0\n",
                                     "# c\n0.5 0 0 0 0 0 0 1\n0.5 1 0 0 0 0 0 1\n")),
         TimestampError, r"duplicate ground-truth stamp 0.500000000 s .* at line 3"),
    Case("duplicate-optiodom",
         lambda tmp: _plain(_optiodom(tmp, RUN_COLS + "0.04,0.2,0,0.02,1,1,1\n")),
         TimestampError, r"duplicate OptiOdom stamp 0.040000000 s .* at line 3"),
    Case("wrap-16-without-flag", lambda tmp: _plain(encoders(tmp / "run", wrap_csv(16))),
         LogFormatError, r"wheel 1 jumps by -65533 ticks between rows 2 and 3 .* half a 16-bit "
         r"counter's range; if the counter wraps, pass --counter-bits 16"),
    Case("wrap-32-without-flag", lambda tmp: _plain(encoders(tmp / "run", wrap_csv(32))),
         LogFormatError, r"half a 32-bit counter's range; if the counter wraps, pass "
         r"--counter-bits 32"),
    Case("32-bit-values-with-16-bit-flag",
         lambda tmp: (encoders(tmp / "run", wrap_csv(32)), {"counter_bits": 16},
                      ["--counter-bits", "16"]),
         LogFormatError, r"outside a 16-bit counter's range"),
    Case("empty-mcap", _empty("e.mcap"), LogFormatError, r"e.mcap: empty file; expected"),
    Case("empty-encoders", _empty("encoders.csv"), LogFormatError,
         r"encoders.csv: empty file; expected a header t,<wheel names...>"),
    Case("empty-tum", _empty("groundtruth.tum"), LogFormatError,
         r"groundtruth.tum: no poses; expected TUM rows t x y z qx qy qz qw"),
    Case("empty-optiodom-run", lambda tmp: _plain(_optiodom(tmp, "")), LogFormatError,
         r"S1_run-01.csv: empty file; expected OptiOdom rows time, x_gt"),
    Case("csv-wrong-header",
         lambda tmp: _plain(encoders(tmp / "run", "time,a,b,c\n0,0,0,0\n")), LogFormatError,
         r"encoder CSV files must start with a header t,<wheel names...>, got 'time,a,b,c' at "
         r"line 1"),
    Case("csv-wrong-row-length",
         lambda tmp: _plain(encoders(tmp / "run", "t,a,b,c\n0,0,0,0\n0.01,1,2\n")),
         LogFormatError, r"encoder CSV rows must have 4 entries \(t and 3 wheels as in the "
         r"header\), got 3 at line 3"),
    Case("csv-fractional-ticks",
         lambda tmp: _plain(encoders(tmp / "run", "t,a,b,c\n0,0,0,0\n0.01,1,2.5,3\n")),
         LogFormatError, r"line 3: tick count '2.5' is not an integer; expected whole ticks"),
    Case("tum-wrong-entry-count",
         lambda tmp: _plain(encoders(tmp / "run", "t,a,b,c\n0,0,0,0\n",
                                     "# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\n1 2 3 4 5\n")),
         LogFormatError, r"TUM trajectory files must have 8 entries per row "
         r"\(t x y z qx qy qz qw\), got 5 at line 3"),
    Case("optiodom-wrong-columns",
         lambda tmp: _plain(_optiodom(tmp, "0,0,0,0,0,0,0\n0.04,0.1,0,0.01,1\n")),
         LogFormatError, r"OptiOdom run rows must have 7 entries \(time, x_gt, y_gt, theta_gt, "
         r"ticks1, ticks2, ticks3\), got 5 at line 2"),
    Case("optiodom-folder-without-metadata",
         lambda tmp: _plain(_optiodom(tmp, RUN_COLS, metadata=False)), LogFormatError,
         r"OptiOdom run files but no <id>_metadata.csv"),
    Case("optiodom-run-without-metadata",
         lambda tmp: _plain(_optiodom(tmp, RUN_COLS, metadata=False) / "S1_run-01.csv"),
         LogFormatError, r"needs its session metadata S1_metadata.csv beside it"),
    Case("not-a-log-folder", lambda tmp: _plain(tmp), LogFormatError,
         r"not a log folder: expected metadata.yaml \(rosbag2\), <id>_metadata.csv"),
    Case("missing-ground-truth-for-an-mcap",
         lambda tmp: (good_mcap(tmp / "g.mcap"), {"ground_truth": tmp / "x.tum"},
                      ["--ground-truth", str(tmp / "x.tum")]),
         LogError, r"x.tum: no such ground-truth file"),
    Case("ground-truth-for-an-optiodom-session",
         lambda tmp: (_optiodom(tmp, RUN_COLS), {"ground_truth": tmp / "x.tum"},
                      ["--ground-truth", str(tmp / "x.tum")]),
         InputError, r"a separate ground-truth file applies to CSV logs and bags, not to an "
         r"OptiOdom session"),
    Case("no-such-path", lambda tmp: _plain(tmp / "missing.mcap"), LogError,
         r"missing.mcap: no such file or folder"),
]


def _build(case: Case, tmp_path: Path) -> tuple[Path, dict[str, Any], list[str]]:
    tmp = tmp_path / "case"
    tmp.mkdir()
    return case.build(tmp)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_reader_raises_our_error(case: Case, tmp_path: Path) -> None:
    path, kwargs, _ = _build(case, tmp_path)
    with pytest.raises(case.error, match=case.pattern):
        read_logs([path], **kwargs)


def _one_line_error(capsys: pytest.CaptureFixture[str], code: int, pattern: str) -> str:
    out = capsys.readouterr()
    assert code == 2
    lines = out.err.splitlines()
    assert len(lines) == 1, out.err
    assert lines[0].startswith("omnical: error: ")
    assert "Traceback" not in out.err
    assert re.search(pattern, lines[0]), lines[0]
    return lines[0]


#: ``info`` lists a bag whose joints topic is not the default one instead of refusing it
#: (tests/test_cli_rosbags.py); the other commands refuse it.
INFO_CASES = [c for c in CASES if c.id != "missing-joints-topic"]


@pytest.mark.parametrize("case", INFO_CASES, ids=[c.id for c in INFO_CASES])
def test_info_exits_2_with_one_line(case: Case, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    path, _, extra = _build(case, tmp_path)
    capsys.readouterr()
    _one_line_error(capsys, main(["info", str(path), *extra]), case.pattern)


@pytest.mark.parametrize("case", CASES[:6], ids=[c.id for c in CASES[:6]])
def test_convert_exits_2_and_writes_nothing(case: Case, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path, _, extra = _build(case, tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    capsys.readouterr()
    code = main(["convert", str(path), "-o", str(out / "x.mcap"), *extra])
    _one_line_error(capsys, code, case.pattern)
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("bits", [16, 32])
def test_counter_flag_reads_the_wrapping_log(bits: int, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    folder = encoders(tmp_path / "run", wrap_csv(bits))
    (run,) = read_logs([folder], counter_bits=bits)
    half = 2 ** (bits - 1)
    np.testing.assert_array_equal(run.ticks[:, 0], [half - 3, half - 1, half + 2])
    assert main(["info", str(folder), "--counter-bits", str(bits)]) == 0
    assert capsys.readouterr().err == ""


def test_a_real_subprocess_gives_one_line_and_exit_2(tmp_path: Path) -> None:
    path = _truncated(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "calib.cli.main", "info", str(path)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "truncated MCAP file" in proc.stderr
