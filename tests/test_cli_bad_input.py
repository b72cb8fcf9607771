"""Every bad input the CLI can meet: one table of argv, exit code and the one line it prints.

Each row builds its files in a fresh folder and returns the argv; :func:`calib.cli.main.main`
runs in-process and must return the row's code with exactly one line on stderr (no traceback)
that matches the row's pattern. For every row that exits 2 the folder must be byte for byte as
it was: nothing written, nothing replaced, no temporary file left. A few rows also run as a
real subprocess, and Ctrl-C is sent to a real ``omnical`` at several delays.

The rows cover the three classes of issue 11's items 1 and 3 and the robot/log, unit and
duplicate log cases of item 2: outputs that would land on inputs or in input log folders, output
paths that cannot be written, run names used as paths; wrongly typed calibration fields, values
out of range, alias bombs, YAML 1.2 numbers, byte-order marks, option values, misspelt keys and
boolean encoder signs; robots that contradict the log, unit mistakes (positions in mm or cm,
headings or joint angles in degrees, tick columns holding angles, times in ms or us) and logs
given twice.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from _pytest.capture import CaptureResult
from test_plausibility import moving_run, scaled

from calib.cli.main import main
from calib.io import write_log
from calib.robot import Calibration, Robot
from calib.runlog import RunLog

OMNICAL = Path(sys.executable).with_name("omnical")
OMR4 = Robot.nominal_omr4()


# ---------------------------------------------------------------------- builders
def synthetic_run(name: str = "r", n: int = 400, seed: int = 7) -> RunLog:
    """A short run with whole ticks and ground truth (not a calibration: never estimated)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    ticks = np.cumsum(rng.integers(-9, 9, (n, 3)), axis=0).astype(float)
    pose = np.column_stack([np.cumsum(rng.normal(0, 1e-3, n)), np.cumsum(rng.normal(0, 1e-3, n)),
                            np.cumsum(rng.normal(0, 1e-3, n))])
    return RunLog(name, OMR4.wheel_names, t, ticks, 28000, t + 0.003, pose)


def mcap(tmp: Path, name: str = "run.mcap", run_name: str = "r", seed: int = 7) -> Path:
    return write_log(tmp / name, synthetic_run(run_name, seed=seed), OMR4)[0]


def csv_run(tmp: Path, name: str = "RUN") -> Path:
    write_log(tmp / name, synthetic_run(name), OMR4, "csv")
    return tmp / name


def robot_yaml(tmp: Path, edit: Callable[[dict], None] | None = None, name: str = "cal.yaml",
               text_edit: Callable[[str], str] | None = None) -> Path:
    """A calibration file (with std, covariance, fit, noise), edited as a mapping or as text."""
    cal = Calibration(OMR4, "shared",
                      std=tuple({"radius_m": 1e-5, "arm_m": 1e-4, "skew_deg": 0.01}
                                for _ in range(3)),
                      covariance_order=("skew_1", "skew_2", "skew_3", "radius", "arm"),
                      covariance=np.diag([1e-4, 1e-4, 1e-4, 1e-10, 1e-8]),
                      fit={"estimator": "graph", "runs": 1})
    d = cal.to_dict()
    d["noise"] = {"slip": 0.01, "mocap_sigma_mm": 0.5, "mocap_sigma_deg": 0.1, "estimated": True}
    if edit is not None:
        edit(d)
    text = yaml.safe_dump(d, sort_keys=False)
    if text_edit is not None:
        text = text_edit(text)
    path = tmp / name
    path.write_text(text, encoding="utf-8")
    return path


def session(tmp: Path, *, bom: bool = False, absurd_tick: str | None = None) -> Path:
    """A synthetic OptiOdom session: metadata and two runs (distinct data)."""
    folder = tmp / "S1"
    folder.mkdir()
    (folder / "S1_metadata.csv").write_text(
        "type,omni3\nngear,12\nencRes,1024\nLi,0.195\nDi,0.102,0.102,0.102\nN,2\n")
    for k in (1, 2):
        rows = ["0,0,0,0,0,0,0"] + [f"{0.04 * i:.2f},{0.001 * i * k},0,{0.002 * i},"
                                    f"{-30 - k},{20 + k},{-7}" for i in range(1, 60)]
        if absurd_tick is not None and k == 2:
            parts = rows[30].split(",")
            parts[4] = absurd_tick
            rows[30] = ",".join(parts)
        text = "\n".join(rows) + "\n"
        (folder / f"S1_run-{k:02d}.csv").write_text(("\ufeff" if bom else "") + text)
    return folder


def encoders(tmp: Path, body: str, tum: str | None = None, *, bom: bool = False) -> Path:
    folder = tmp / "run"
    folder.mkdir()
    (folder / "encoders.csv").write_text(("\ufeff" if bom else "") + body)
    if tum is not None:
        (folder / "groundtruth.tum").write_text(("\ufeff" if bom else "") + tum)
    return folder


ENC = "t,wheel_1,wheel_2,wheel_3\n0,0,0,0\n0.01,1,2,3\n0.02,2,4,6\n"
TUM = "# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\n0.02 0.001 0 0 0 0 0 1\n"


def _sub(*pairs: str) -> Callable[[str], str]:
    """A text edit replacing ``old`` by ``new`` once for each pair; each ``old`` must occur."""

    def edit(text: str) -> str:
        for old, new in zip(pairs[::2], pairs[1::2], strict=True):
            assert old in text, old
            text = text.replace(old, new, 1)
        return text

    return edit


def unit_mistake(tmp: Path, fmt: str = "mcap", **scale: float) -> Path:
    """A 30 s run whose wheels and ground truth agree, then scaled (:func:`scaled`): xy, yaw,
    time or ticks in another unit; an MCAP file or a CSV folder."""
    run = scaled(moving_run(), fmt=fmt, **scale)
    if fmt == "mcap":
        return write_log(tmp / "u.mcap", run, OMR4)[0]
    write_log(tmp / "U", run, OMR4, "csv")
    return tmp / "U"


def optiodom_degrees(tmp: Path) -> Path:
    """An OptiOdom session (one 30 s run at 25 Hz) with its headings in degrees."""
    run = moving_run(Robot.optiodom_omni3(), rate_hz=25.0)
    folder = tmp / "S2"
    folder.mkdir()
    (folder / "S2_metadata.csv").write_text(
        "type,omni3\nngear,12\nencRes,1024\nLi,0.195\nDi,0.102,0.102,0.102\nN,1\n")
    inc = np.vstack([np.zeros((1, 3)), np.diff(run.ticks, axis=0)]).astype(int)
    rows = [f"{t:.2f},{x:.9f},{y:.9f},{np.degrees(th):.9f},{a},{b},{c}"
            for t, (x, y, th), (a, b, c) in zip(run.enc_t, run.gt_pose, inc, strict=True)]
    (folder / "S2_run-01.csv").write_text("\n".join(rows) + "\n")
    return folder


def alias_bomb(tmp: Path) -> Path:
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, cur in zip("abcdef", "bcdefg", strict=True):
        lines.append(f"{cur}: &{cur} [" + ",".join([f"*{prev}"] * 9) + "]")
    lines.append("format: [*g]")
    path = tmp / "bomb.yaml"
    path.write_text("\n".join(lines) + "\n")
    assert path.stat().st_size < 600
    return path


def readonly_folder(tmp: Path) -> Path:
    folder = tmp / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    return folder


def _set(path: str, value: object) -> Callable[[dict], None]:
    """An edit that sets ``d[a][b]...`` (``wheels.0.std`` style keys)."""

    def edit(d: dict) -> None:
        *head, last = path.split(".")
        node: object = d
        for key in head:
            node = node[int(key)] if isinstance(node, list) else node[key]  # type: ignore[index]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value  # type: ignore[index]

    return edit


def _rename(path: str, new: str) -> Callable[[dict], None]:
    """An edit that renames the key at ``path`` to ``new`` (a misspelling)."""

    def edit(d: dict) -> None:
        *head, last = path.split(".")
        node: object = d
        for key in head:
            node = node[int(key)] if isinstance(node, list) else node[key]  # type: ignore[index]
        node[new] = node.pop(last)  # type: ignore[union-attr]

    return edit


# ---------------------------------------------------------------------- the table
@dataclass(frozen=True)
class Row:
    """One bad (or formerly mishandled) input: ``setup(tmp) -> argv``, exit code, one line."""

    id: str
    setup: Callable[[Path], list[str]]
    code: int
    pattern: str
    subprocess: bool = False


def _info_robot(edit: Callable[[dict], None] | None = None, **kw: object
                ) -> Callable[[Path], list[str]]:
    def setup(tmp: Path) -> list[str]:
        return ["info", str(mcap(tmp)), "--robot", str(robot_yaml(tmp, edit, **kw))]

    return setup


def _calibrate(tmp: Path, *extra: str) -> list[str]:
    return ["calibrate", str(mcap(tmp)), "--robot", "omr4", "--quiet", *extra]


def _calibrate_log(tmp: Path, log: Path) -> list[str]:
    return ["calibrate", str(log), "--robot", "omr4", "-o", str(tmp / "c.yaml"), "--quiet"]


def _tum_in_ms(folder: Path) -> Path:
    """The CSV folder with the times of its TUM file (only) in milliseconds."""
    tum = folder / "groundtruth.tum"
    lines = [line if line.startswith("#") else " ".join(
        [f"{float(line.split()[0]) * 1000:.6f}", *line.split()[1:]])
        for line in tum.read_text().splitlines()]
    tum.write_text("\n".join(lines) + "\n")
    return folder


def _hard_link(tmp: Path) -> list[str]:
    log = mcap(tmp)
    os.link(log, tmp / "same.mcap")
    return ["calibrate", str(log), "--robot", "omr4", "-o", str(tmp / "same.mcap")]


def _sym_link(tmp: Path) -> list[str]:
    log = mcap(tmp)
    (tmp / "alias.mcap").symlink_to(log)
    return ["calibrate", str(log), "--robot", "omr4", "-o", str(tmp / "alias.mcap")]


ROWS = [
    # ---- item 1: no command writes over its inputs (exit 2 before any work)
    Row("calibrate-o-is-its-input-log",
        lambda t: _calibrate(t, "-o", str(t / "run.mcap")), 2,
        r"run\.mcap: is an input of this command; refusing to overwrite it", subprocess=True),
    Row("calibrate-o-is-a-hard-link-to-the-log", _hard_link, 2,
        r"same\.mcap: is an input of this command"),
    Row("calibrate-o-is-a-symlink-to-the-log", _sym_link, 2,
        r"alias\.mcap: is an input of this command"),
    Row("calibrate-o-is-its-robot-file",
        lambda t: ["calibrate", str(mcap(t)), "--robot", str(robot_yaml(t)), "-o",
                   str(t / "cal.yaml")], 2, r"cal\.yaml: is an input of this command"),
    Row("calibrate-o-is-its-ground-truth",
        lambda t: ["calibrate", str(encoders(t, ENC)), "--robot", "omr4", "--ground-truth",
                   str((t / "gt.tum").write_text(TUM) and t / "gt.tum"), "-o",
                   str(t / "gt.tum")], 2, r"gt\.tum: is an input of this command"),
    Row("calibrate-report-inside-the-log-folder",
        lambda t: ["calibrate", str(csv_run(t)), "--robot", "omr4", "-o", str(t / "c.yaml"),
                   "--report", str(t / "RUN" / "report")], 2,
        r"RUN/report: is inside the input log folder .*RUN; refusing to write into a log"),
    Row("convert-encoders-into-its-own-folder",
        lambda t: ["convert", str(csv_run(t) / "encoders.csv"), "-o", str(t / "RUN")], 2,
        r"RUN: is the input log folder .*RUN; refusing to write into a log"),
    Row("convert-mcap-onto-itself",
        lambda t: ["convert", str(mcap(t)), "-o", str(t / "run.mcap")], 2,
        r"run\.mcap: is an input of this command"),
    Row("convert-session-into-the-session",
        lambda t: ["convert", str(session(t)), "-o", str(t / "S1") + "/", "--format", "mcap"], 2,
        r"S1: is the input log folder"),
    Row("evaluate-tum-into-the-run-folder",
        lambda t: ["evaluate", str(csv_run(t)), "--robot", "omr4", "--tum", str(t / "RUN")], 2,
        r"RUN: is the input log folder"),
    Row("export-o-is-its-calibration",
        lambda t: ["export", str(robot_yaml(t)), "--to", "omni-wheel-drive-controller", "-o",
                   str(t / "cal.yaml")], 2, r"cal\.yaml: is an input of this command"),
    Row("simulate-truth-would-overwrite-its-robot",
        lambda t: ["simulate", "--robot", str(robot_yaml(t, name="run.truth.yaml")),
                   "--duration", "1", "--seed", "1", "-o", str(t / "run.mcap"), "--quiet"], 2,
        r"run\.truth\.yaml: is an input of this command"),
    Row("power-o-is-its-robot-file",
        lambda t: ["power", "--robot", str(robot_yaml(t)), "-o", str(t / "cal.yaml")], 2,
        r"cal\.yaml: exists and is not a folder"),
    # ---- item 1: every output path is checked before the work starts
    Row("calibrate-o-is-a-folder",
        lambda t: (t / "out").mkdir() or _calibrate(t, "-o", str(t / "out")), 2,
        r"out: is a folder; expected a file name"),
    Row("calibrate-o-in-a-read-only-folder",
        lambda t: _calibrate(t, "-o", str(readonly_folder(t) / "c.yaml")), 2,
        r"ro/c\.yaml: the output folder .*ro is read-only"),
    Row("calibrate-o-in-a-missing-folder",
        lambda t: _calibrate(t, "-o", str(t / "no" / "c.yaml")), 2,
        r"no/c\.yaml: the output folder .*no does not exist"),
    Row("calibrate-report-is-a-file",
        lambda t: (t / "rep.txt").write_text("mine") and _calibrate(
            t, "-o", str(t / "c.yaml"), "--report", str(t / "rep.txt")), 2,
        r"rep\.txt: exists and is not a folder; expected a folder"),
    Row("calibrate-o-is-read-only",
        lambda t: ((t / "c.yaml").write_text("old"), (t / "c.yaml").chmod(0o444),
                   _calibrate(t, "-o", str(t / "c.yaml")))[2], 2,
        r"c\.yaml: is read-only; not replacing it"),
    Row("simulate-truth-path-is-a-folder",
        lambda t: (t / "run.truth.yaml").mkdir() or [
            "simulate", "--robot", "omr4", "--duration", "1", "--seed", "1", "-o",
            str(t / "run.mcap"), "--quiet"], 2, r"run\.truth\.yaml: is a folder"),
    Row("evaluate-tum-is-a-file",
        lambda t: (t / "tum").write_text("") or [
            "evaluate", str(mcap(t)), "--robot", "omr4", "--tum", str(t / "tum")], 2,
        r"tum: exists and is not a folder"),
    Row("power-o-in-a-missing-folder",
        lambda t: ["power", "--robot", "omr4", "-o", str(t / "a" / "b")], 2,
        r"a/b: the output folder .*a does not exist"),
    # ---- item 3: calibration fields of the wrong type
    Row("calibration-fit-not-a-mapping", _info_robot(_set("fit", 5)), 2,
        r"cal\.yaml: field 'fit' must be a mapping \(the fit summary\), got 5"),
    Row("calibration-covariance-not-a-mapping", _info_robot(_set("covariance", 5)), 2,
        r"cal\.yaml: covariance must be a mapping of order, matrix, got 5"),
    Row("calibration-covariance-matrix-of-strings",
        _info_robot(_set("covariance.matrix", [["a"] * 5] * 5)), 2,
        r"covariance\.matrix must hold numbers only, got 'a'"),
    Row("calibration-covariance-order-not-a-list", _info_robot(_set("covariance.order", 3)), 2,
        r"covariance\.order must be a list of parameter names, got 3"),
    Row("calibration-std-not-a-mapping", _info_robot(_set("wheels.1.std", 5)), 2,
        r"wheels\[1\]\.std must be a mapping of radius_m, arm_m, skew_deg, got 5"),
    Row("calibration-std-value-a-string", _info_robot(_set("wheels.0.std.radius_m", "tiny")), 2,
        r"wheels\[0\]\.std: field 'radius_m' must be a number, got 'tiny'"),
    Row("calibration-noise-slip-a-string", _info_robot(_set("noise.slip", "a lot")), 2,
        r"field 'noise\.slip' must be a non-negative number, got 'a lot'"),
    Row("calibration-extrinsic-estimated-not-a-bool",
        _info_robot(_set("mocap_extrinsic.estimated", "maybe")), 2,
        r"mocap_extrinsic: field 'estimated' must be true or false, got 'maybe'"),
    Row("calibration-evaluated-with-a-bad-fit", lambda t: [
        "evaluate", str(mcap(t)), "--robot", str(robot_yaml(t, _set("fit", [1, 2])))], 2,
        r"field 'fit' must be a mapping"),
    # ---- item 3: values out of range in logs
    Row("csv-tick-1e30",
        lambda t: ["info", str(encoders(t, "t,a,b,c\n0,0,0,0\n0.01,1e30,0,0\n"))], 2,
        r"line 3: tick count 1e30 is out of range; expected at most 2\^53"),
    Row("csv-time-1e12",
        lambda t: ["info", str(encoders(t, "t,a,b,c\n0,0,0,0\n1e12,1,0,0\n"))], 2,
        r"line 3: time 1e12 s is out of range .*milliseconds, microseconds or nanoseconds\?"),
    Row("tum-time-in-nanoseconds",
        lambda t: ["info", str(encoders(t, ENC, "1700000000000000000 0 0 0 0 0 0 1\n"))], 2,
        r"groundtruth\.tum: line 1: time 1700000000000000000 s is out of range"),
    Row("optiodom-one-absurd-tick",
        lambda t: ["calibrate", str(session(t, absurd_tick="1000000000000000")), "-o",
                   str(t / "c.yaml"), "--quiet"], 2,
        r"S1_run-02\.csv: wheel wheel_1 counts 1000000000000000 ticks in 40 ms at 1\.200 s, "
        r".* m/s at its rim .*expected at most 50 m/s: a corrupt tick count"),
    Row("optiodom-absurd-tick-evaluate",
        lambda t: ["evaluate", str(session(t, absurd_tick="-99999999")), "--robot",
                   "optiodom-omni3"], 2, r"counts 99999999 ticks in 40 ms"),
    # ---- item 3: options
    Row("window-s-nan", lambda t: _calibrate(t, "-o", str(t / "c.yaml"), "--window-s", "nan"), 2,
        r"--window-s must be positive \(a finite number > 0\), at most 1e\+06, got 'nan'",
        subprocess=True),
    Row("max-iterations-negative",
        lambda t: _calibrate(t, "-o", str(t / "c.yaml"), "--max-iterations", "-5"), 2,
        r"--max-iterations must be a positive integer, at most 1e\+06, got '-5'"),
    Row("mocap-sigma-inf",
        lambda t: _calibrate(t, "-o", str(t / "c.yaml"), "--mocap-sigma-mm", "inf"), 2,
        r"--mocap-sigma-mm must be positive"),
    Row("rpe-delta-zero", lambda t: ["evaluate", str(mcap(t)), "--robot", "omr4",
                                     "--rpe-delta", "0"], 2,
        r"--rpe-delta must be a positive integer, got '0'"),
    Row("simulate-duration-1e9",
        lambda t: ["simulate", "--robot", "omr4", "--duration", "1e9", "--seed", "1", "-o",
                   str(t / "big.mcap"), "--quiet"], 2,
        r"a 1e\+09 s run needs about [0-9.]+ TiB of memory, more than the [0-9.]+ [GMT]iB "
        r"available", subprocess=True),
    Row("simulate-seed-negative",
        lambda t: ["simulate", "--robot", "omr4", "--duration", "1", "--seed", "-1", "-o",
                   str(t / "x.mcap")], 2, r"--seed must be an integer >= 0, got '-1'"),
    Row("simulate-step-hz-a-word",
        lambda t: ["simulate", "--robot", "omr4", "--duration", "1", "--seed", "1",
                   "--step-hz", "fast", "-o", str(t / "x.mcap")], 2,
        r"--step-hz must be at least 1, at most 100000, got 'fast'"),
    Row("export-rate-nan",
        lambda t: ["export", str(robot_yaml(t)), "--to", "omni-wheel-drive-controller", "-o",
                   str(t / "p.yaml"), "--rate-hz", "nan"], 2,
        r"--rate-hz must be at least 0\.1, at most 100000, got 'nan'"),
    # ---- item 3: YAML
    Row("yaml-alias-bomb", lambda t: ["info", str(mcap(t)), "--robot", str(alias_bomb(t))], 2,
        r"bomb\.yaml: the document expands to more than 200000 nodes \(YAML aliases\); "
        r"refusing to read it", subprocess=True),
    Row("yaml-recursive-alias",
        lambda t: (t / "r.yaml").write_text("format: &a [*a]\n") and [
            "info", str(mcap(t)), "--robot", str(t / "r.yaml")], 2,
        r"r\.yaml: a YAML alias refers to a node that contains it"),
    Row("yaml-long-value-is-cut",
        lambda t: ["info", str(mcap(t)), "--robot",
                   str(robot_yaml(t, _set("format", "x" * 5000)))], 2,
        r"field 'format' must be .*, got 'x{10,30}\.\.\.x{10,30}'$"),
    Row("yaml-duplicate-key",
        lambda t: ["info", str(mcap(t)), "--robot", str(robot_yaml(
            t, text_edit=_sub("name: omr4\n", "name: omr4\nname: other\n")))],
        2, r"cal\.yaml: not valid YAML at line 3 \(duplicate key 'name'\)"),
    Row("yaml-deeply-nested",
        lambda t: (t / "deep.yaml").write_text("[" * 5000 + "]" * 5000) and [
            "info", str(mcap(t)), "--robot", str(t / "deep.yaml")], 2,
        r"deep\.yaml: not valid YAML \(nested too deeply\)"),
    Row("yaml-scientific-notation-is-a-number",
        lambda t: ["info", str(mcap(t)), "--robot", str(robot_yaml(t, text_edit=_sub(
            "ticks_per_rev: 28000", "ticks_per_rev: 2.8e4", "radius_m: 0.04", "radius_m: 4e-2",
            "arm_m: 0.2", "arm_m: 2.0E-1")))], 0, r"^$"),
    Row("yaml-bom-is-accepted",
        lambda t: ["info", str(mcap(t)), "--robot",
                   str(robot_yaml(t, text_edit=lambda s: "\ufeff" + s))], 0, r"^$"),
    Row("misspelt-wheel-key", _info_robot(_rename("wheels.2.skew_deg", "skew")), 2,
        r"cal\.yaml: wheels\[2\]: unknown field 'skew'; did you mean 'skew_deg'\?"),
    Row("misspelt-top-key", _info_robot(_rename("ticks_per_rev", "tick_per_rev")), 2,
        r"cal\.yaml: unknown field 'tick_per_rev'; did you mean 'ticks_per_rev'\?"),
    Row("misspelt-std-key", _info_robot(_rename("wheels.0.std.radius_m", "radius")), 2,
        r"wheels\[0\]\.std: unknown field 'radius'; did you mean 'radius_m'\?"),
    Row("misspelt-noise-key", _info_robot(_rename("noise.slip", "slipp")), 2,
        r"noise: unknown field 'slipp'; did you mean 'slip'\?"),
    Row("misspelt-extrinsic-key", _info_robot(_rename("mocap_extrinsic.x_m", "x_mm")), 2,
        r"mocap_extrinsic: unknown field 'x_mm'; did you mean 'x_m'\?"),
    Row("misspelt-covariance-key", _info_robot(_rename("covariance.matrix", "matrx")), 2,
        r"covariance: unknown field 'matrx'; did you mean 'matrix'\?"),
    Row("misspelt-topic", _info_robot(_set("topics", {"joint": "/j"})), 2,
        r"unknown topics \['joint'\]; expected \['imu', 'joints', 'pose'\]; did you mean "
        r"'joints'\?"),
    Row("unknown-key-lists-the-fields", _info_robot(_set("colour", "red")), 2,
        r"unknown field 'colour'; expected one of format, name, ticks_per_rev"),
    Row("boolean-encoder-sign", _info_robot(_set("wheels.0.encoder_sign", True)), 2,
        r"wheels\[0\]: field 'encoder_sign' must be 1 or -1, got True"),
    Row("boolean-radius", _info_robot(_set("wheels.1.radius_m", True)), 2,
        r"wheels\[1\]: field 'radius_m' must be a number, got True"),
    Row("parallel-wheels-are-degenerate",
        _info_robot(lambda d: d["wheels"][1].update(beta_deg=360.0)), 2,
        r"the wheel directions are degenerate \(condition number .* in natural units"),
    # ---- found by fuzzing every subcommand (truncated and corrupted files, wrong types, NaN,
    # huge numbers, empty folders, folders where files are expected)
    Row("tum-position-1e308",
        lambda t: ["info", str(encoders(t, ENC, "0 1e308 0 0 0 0 0 1\n"))], 2,
        r"groundtruth\.tum: line 1: position x = 1e\+308 m is out of range; expected at most "
        r"1e\+09 m"),
    Row("optiodom-ngear-1e308",
        lambda t: (session(t), (t / "S1" / "S1_metadata.csv").write_text(
            "type,omni3\nngear,1e308\nencRes,1024\nLi,0.195\nDi,0.102,0.102,0.102\nN,2\n"),
            ["info", str(t / "S1")])[2], 2,
        r"ngear x encRes = inf ticks per revolution; expected 1 to 1e\+12"),
    Row("robot-radius-1e-300", _info_robot(_set("wheels.0.radius_m", 1e-300)), 2,
        r"field 'radius_m' must be between 1e-06 and 1000 m, got 1e-300"),
    Row("robot-arm-1e308-as-truth",
        lambda t: ["simulate", "--robot", "omr4", "--truth", str(robot_yaml(
            t, _set("wheels.1.arm_m", 1e308))), "--duration", "1", "--seed", "1", "-o",
            str(t / "s.mcap")], 2, r"field 'arm_m' must be between"),
    Row("yaml-tag-that-does-not-fit",
        lambda t: ["info", str(mcap(t)), "--robot", str(robot_yaml(
            t, text_edit=_sub("ticks_per_rev: 28000", "ticks_per_rev: !!int 1.5")))], 2,
        r"not valid YAML \(a tagged value: invalid literal for int\(\)"),
    Row("yaml-python-tag",
        lambda t: ["info", str(mcap(t)), "--robot", str(robot_yaml(
            t, text_edit=_sub("name: omr4", "name: !!python/object/apply:os.system ['true']")))],
        2, r"not valid YAML at line 2 \(could not determine a constructor"),
    Row("waypoint-nan", lambda t: (t / "wp.txt").write_text("0 0 0.3 0\n1 0 nan 0\n") and [
        "simulate", "--robot", "omr4", "--waypoints", str(t / "wp.txt"), "--duration", "1",
        "--seed", "1", "-o", str(t / "w.mcap")], 2,
        r"wp\.txt: line 2: v = nan; expected a finite number of at most 100 in magnitude"),
    Row("waypoint-1e308", lambda t: (t / "wp.txt").write_text("0 0 0.3 0\n1 -1e308 0.3 0\n") and [
        "simulate", "--robot", "omr4", "--waypoints", str(t / "wp.txt"), "--duration", "1",
        "--seed", "1", "-o", str(t / "w.mcap")], 2, r"line 2: y = -1e\+308; expected"),
    Row("waypoints-a-folder", lambda t: (t / "wp").mkdir() or [
        "simulate", "--robot", "omr4", "--waypoints", str(t / "wp"), "--duration", "1",
        "--seed", "1", "-o", str(t / "w.mcap")], 2, r"wp: cannot read waypoint file"),
    Row("robot-a-folder", lambda t: (t / "r").mkdir() or [
        "info", str(mcap(t)), "--robot", str(t / "r")], 2,
        r"r: is a folder; expected a robot file"),
    Row("empty-log-folder", lambda t: (t / "e").mkdir() or [
        "calibrate", str(t / "e"), "--robot", "omr4", "-o", str(t / "c.yaml")], 2,
        r"e: not a log folder"),
    Row("simulate-step-hz-1e308",
        lambda t: ["simulate", "--robot", "omr4", "--duration", "1", "--seed", "1", "--step-hz",
                   "1e308", "-o", str(t / "x.mcap")], 2,
        r"--step-hz must be at least 1, at most 100000, got '1e308'"),
    Row("export-rate-1e-320",
        lambda t: ["export", str(robot_yaml(t)), "--to", "omni-wheel-drive-controller", "-o",
                   str(t / "p.yaml"), "--rate-hz", "1e-320"], 2,
        r"--rate-hz must be at least 0\.1, at most 100000, got '1e-320'"),
    Row("power-direction-step-1e-320",
        lambda t: ["power", "--robot", "omr4", "-o", str(t / "pw"), "--direction-step",
                   "1e-320"], 2, r"--direction-step must be in \[0\.18, 90\] deg"),
    Row("power-speed-step-1e-320",
        lambda t: ["power", "--robot", "omr4", "-o", str(t / "pw"), "--speed-step", "1e-320"], 2,
        r"--speed-max/--speed-step: at most 2001 grid values, got 3e\+320|got inf"),
    Row("power-target-speed-1e308",
        lambda t: ["power", "--robot", "omr4", "-o", str(t / "pw"), "--target-speed", "1e308"],
        2, r"--target-speed must be a finite number, at most 100 in magnitude, got '1e308'"),
    # ---- item 3: byte-order marks in text logs
    Row("bom-csv-and-tum", lambda t: ["info", str(encoders(t, ENC, TUM, bom=True))], 0, r"^$"),
    Row("bom-optiodom", lambda t: ["info", str(session(t, bom=True))], 0, r"^$"),
    # ---- item 2: a robot file that does not match the log
    Row("mcap-record-ticks-vs-robot",
        lambda t: ["evaluate", str(mcap(t)), "--robot", "optiodom-omni3"], 2,
        r"run\.mcap: the log records 28000 ticks per revolution \(its omnical record\), the "
        r"robot 'optiodom-omni3' 12288; is this the robot that recorded the log\?"),
    Row("optiodom-session-with-omr4",
        lambda t: ["evaluate", str(session(t)), "--robot", "omr4"], 2,
        r"S1_run-01\.csv: the log records 12288 ticks per revolution \(OptiOdom metadata "
        r"\(ngear 12 x encRes 1024\)\), the robot 'omr4' 28000"),
    Row("optiodom-session-with-another-geometry",
        lambda t: ["evaluate", str(session(t)), "--robot", str(robot_yaml(
            t, lambda d: d.update(ticks_per_rev=12288)))], 2,
        r"S1: wheel 1 has encoder_sign -1 in the log's own robot description, 1 in the robot "
        r"'omr4'"),
    Row("csv-record-ticks-vs-robot",
        lambda t: ["calibrate", str(csv_run(t)), "--robot", "optiodom-omni3", "-o",
                   str(t / "c.yaml")], 2, r"the log records 28000 ticks per revolution "
        r"\(omnical\.json\), the robot 'optiodom-omni3' 12288"),
    # ---- item 2: unit mistakes are named before any fit (calib.plausibility)
    Row("calibrate-poses-in-millimetres",
        lambda t: _calibrate_log(t, unit_mistake(t, xy=1000.0)), 2,
        r"u\.mcap: ground-truth positions look like millimetres: they move 99\d\.\dx as far as "
        r"the wheels of robot 'omr4' imply \(median over \d+ windows\); give them in metres",
        subprocess=True),
    Row("evaluate-poses-in-centimetres",
        lambda t: ["evaluate", str(unit_mistake(t, "csv", xy=100.0)), "--robot", "omr4"], 2,
        r"U/encoders\.csv: ground-truth positions look like centimetres: they move 99\.\d+x "),
    Row("optiodom-headings-in-degrees",
        lambda t: ["calibrate", str(optiodom_degrees(t)), "-o", str(t / "c.yaml"), "--quiet"], 2,
        r"S2_run-01\.csv: ground-truth headings look like degrees: they turn 5[67]\.\d+x as far "
        r"as the wheels of robot 'optiodom-omni3' imply .*; give them in radians"),
    Row("calibrate-joint-angles-in-degrees",
        lambda t: _calibrate_log(t, unit_mistake(t, ticks=180 / np.pi)), 2,
        r"u\.mcap: the ground truth moves 0\.01\d+x and turns 0\.01\d+x as far as the wheels "
        r"of robot 'omr4' imply .*: the joint positions look like degrees, not radians \(and "
        r"they are not whole ticks\)"),
    Row("evaluate-tick-columns-in-degrees",
        lambda t: ["evaluate", str(unit_mistake(t, "csv", ticks=360 / 28000)), "--robot",
                   "omr4"], 2,
        r"the tick columns look like wheel angles in degrees \(360 per revolution, the robot "
        r"counts 28000\); give raw encoder ticks"),
    Row("robot-radius-ten-times-the-logs",
        lambda t: ["evaluate", str(unit_mistake(t)), "--robot",
                   str(robot_yaml(t, lambda d: [w.update(radius_m=0.4) for w in d["wheels"]]))],
        2, r"the ground truth moves 0\.(1|0999)\d*x and turns 0\.(1|0999)\d*x as far as the "
        r"wheels of robot "
        r"'omr4' imply .*: the wheels imply 10\.?\d*x the motion: is ticks_per_rev \(28000\) "
        r"or radius_m of the robot file this robot's"),
    Row("calibrate-csv-times-in-milliseconds",
        lambda t: _calibrate_log(t, unit_mistake(t, "csv", time=1000.0)), 2,
        r"U/encoders\.csv: encoder samples are 10 s apart \(0\.1 Hz\) over 3e\+04 s; times "
        r"look like milliseconds \(100 Hz over 30 s if they are\); give times in seconds"),
    Row("evaluate-csv-times-in-microseconds",
        lambda t: ["evaluate", str(unit_mistake(t, "csv", time=1e6)), "--robot", "omr4"], 2,
        r"times look like microseconds \(100 Hz over 30 s if they are\)"),
    Row("tum-times-in-milliseconds",
        lambda t: ["evaluate", str(_tum_in_ms(unit_mistake(t, "csv"))), "--robot", "omr4"], 2,
        r"ground-truth poses are 10 s apart over 3e\+04 s, "
        r"the encoders span 30 s; ground-truth times look like milliseconds"),
    # ---- item 2: the same log given twice (refused, naming both)
    Row("same-log-twice-by-path",
        lambda t: ["evaluate", str(mcap(t)), str(t / "run.mcap"), "--robot", "omr4"], 2,
        r"run\.mcap: given twice; give each log once \(a run counted twice would shrink the "
        r"reported standard deviations by sqrt\(2\)\)"),
    Row("same-log-by-another-path",
        lambda t: (t / "d").mkdir() or ["evaluate", str(mcap(t)), str(t / "d" / ".." /
                                        "run.mcap"), "--robot", "omr4"], 2,
        r"run\.mcap and .*d/\.\./run\.mcap are the same file; give each log once"),
    Row("same-log-as-a-byte-copy",
        lambda t: (shutil.copy(mcap(t), t / "copy.mcap") and [
            "calibrate", str(t / "run.mcap"), str(t / "copy.mcap"), "--robot", "omr4", "-o",
            str(t / "c.yaml")]), 2,
        r"run\.mcap and .*copy\.mcap hold the same data \(a copy of one log\?\)"),
    Row("session-and-its-run-file",
        lambda t: ["calibrate", str(session(t)), str(t / "S1" / "S1_run-02.csv"), "-o",
                   str(t / "c.yaml")], 2,
        r"S1_run-02\.csv: given twice"),
]


def _snapshot(folder: Path) -> dict[str, tuple[int, str]]:
    """Every path below ``folder`` with its mode and content digest (folders: mode only)."""
    out: dict[str, tuple[int, str]] = {}
    for p in sorted(folder.rglob("*")):
        st = p.lstat()
        digest = "" if p.is_dir() or p.is_symlink() else hashlib.sha256(p.read_bytes()).hexdigest()
        out[str(p.relative_to(folder))] = (stat.S_IMODE(st.st_mode), digest)
    return out


def run_in_process(setup: Callable[[Path], list[str]], tmp_path: Path,
                   capsys: pytest.CaptureFixture[str]
                   ) -> tuple[int, CaptureResult[str], dict[str, tuple[int, str]]]:
    """Build a row's files, snapshot the folder, run :func:`main` in-process (no traceback).

    Returns the exit code, what it printed and the snapshot from before it ran.
    """
    argv = setup(tmp_path)
    before = _snapshot(tmp_path)
    capsys.readouterr()
    code = main(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, captured, before


def check_row(row: Row, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """Run one row in-process and check its code, its one line and the untouched folder;
    returns what it printed on stdout."""
    code, captured, before = run_in_process(row.setup, tmp_path, capsys)
    err = captured.err
    assert code == row.code, err
    if row.code == 0:
        assert err == "", err
        return captured.out
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("omnical: error: "), lines[0]
    assert re.search(row.pattern, lines[0]), lines[0]
    assert _snapshot(tmp_path) == before, "a command that exits 2 must leave its files alone"
    return captured.out


@pytest.mark.parametrize("row", ROWS, ids=[r.id for r in ROWS])
def test_every_bad_input_gets_its_exit_code_and_one_line(
        row: Row, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    check_row(row, tmp_path, capsys)


@pytest.mark.parametrize("row", [r for r in ROWS if r.subprocess],
                         ids=[r.id for r in ROWS if r.subprocess])
def test_as_a_real_subprocess(row: Row, tmp_path: Path) -> None:
    argv = row.setup(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "calib.cli.main", *argv], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == row.code, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert re.search(row.pattern, lines[0]), lines[0]


# ---------------------------------------------------------------------- names and outputs
def test_a_run_name_from_the_log_stays_inside_the_output_folder(tmp_path: Path) -> None:
    for name, safe in (("../../escape", "_.._escape"), ("/abs/x", "_abs_x")):
        work = tmp_path / safe
        work.mkdir()
        log = mcap(work, run_name=name)
        out = work / "out"
        out.mkdir()
        assert main(["convert", str(log), "-o", f"{out}/", "--format", "mcap", "--robot",
                     "omr4", "-q"]) == 0
        assert sorted(p.name for p in out.iterdir()) == [f"{safe}.mcap"]
        assert sorted(p.name for p in work.iterdir()) == ["out", "run.mcap"]
        assert main(["evaluate", str(log), "--robot", "omr4", "--tum", str(work / "tum"),
                     "--json"]) == 0
        assert sorted(p.name for p in (work / "tum").iterdir()) == [
            f"{safe}_calibrated.tum", f"{safe}_ground_truth.tum"]
        assert not Path("/abs").exists()


def test_replacing_an_output_keeps_its_permissions(tmp_path: Path) -> None:
    log = mcap(tmp_path)
    out = tmp_path / "out.mcap"
    out.write_bytes(b"old")
    out.chmod(0o600)
    assert main(["convert", str(log), "-o", str(out), "--robot", "omr4", "-q"]) == 0
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap", "run.mcap"]


def test_a_255_character_output_name_works(tmp_path: Path) -> None:
    log = mcap(tmp_path)
    name = "n" * 250 + ".mcap"
    assert main(["convert", str(log), "-o", str(tmp_path / name), "--robot", "omr4", "-q"]) == 0
    assert (tmp_path / name).stat().st_size > 0
    csv_name = "c" * 255
    assert main(["convert", str(log), "-o", str(tmp_path / csv_name), "--robot", "omr4",
                 "-q"]) == 0
    assert (tmp_path / csv_name / "encoders.csv").is_file()


def test_a_failing_truth_write_leaves_no_log(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """The disk fills up while simulate writes the truth, after the log: neither is written,
    nothing is left behind, and the message names the user's path, not a temporary one."""

    def disk_full(self: Calibration, path: object) -> None:
        Path(str(path)).write_text("format: omnical-calib")
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(Calibration, "write", disk_full)
    code = main(["simulate", "--robot", "omr4", "--duration", "2", "--seed", "1", "-o",
                 str(tmp_path / "run.mcap"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err == (f"omnical: error: {tmp_path / 'run.truth.yaml'}: No space left on device; "
                   "nothing was written\n")
    assert list(tmp_path.iterdir()) == []


def simulated_log(folder: Path, name: str, duration_s: float, seed: int) -> Path:
    """``omnical simulate`` of OMR IV into ``folder/name``."""
    assert main(["simulate", "--robot", "omr4", "--duration", f"{duration_s:g}", "--seed",
                 str(seed), "-o", str(folder / name), "--quiet"]) == 0
    return folder / name


@pytest.fixture(scope="module")
def sim_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_log(tmp_path_factory.mktemp("sim"), "sim.mcap", 20, 3)


def test_ctrl_c_during_the_report_leaves_no_calibration(
        sim_mcap: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C once the calibration and the whole report are written to their staged files:
    exit 130, one line, and neither the calibration nor any of the report is in place."""
    import calib.cli.calibrate as calibrate_cli

    real = calibrate_cli.write_report

    def report_then_ctrl_c(*args: object, **kwargs: object) -> list[Path]:
        written = real(*args, **kwargs)  # type: ignore[arg-type]
        assert written
        raise KeyboardInterrupt

    monkeypatch.setattr(calibrate_cli, "write_report", report_then_ctrl_c)
    old = tmp_path / "c.yaml"
    old.write_text("previous calibration")
    code = main(["calibrate", str(sim_mcap), "--robot", "omr4", "-o", str(old), "--report",
                 str(tmp_path / "rep"), "--quiet"])
    assert code == 130
    assert capsys.readouterr().err == "omnical: interrupted\n"
    assert old.read_text() == "previous calibration"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml"]


# ---------------------------------------------------------------------- Ctrl-C
def _startup_s() -> float:
    """How long this Python takes to start and exit doing nothing (its own start-up, which no
    program can interrupt cleanly), the slowest of three."""
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        times.append(time.perf_counter() - t0)
    return max(times)


@pytest.mark.skipif(not OMNICAL.exists(), reason="the omnical console script is not installed")
def test_ctrl_c_at_any_moment_exits_130_with_one_line(tmp_path: Path) -> None:
    """SIGINT to the real ``omnical`` program from 0.05 s to 1.5 s after the interpreter's own
    start-up (imports, plug-in loading, simulation): exit 130, exactly ``omnical: interrupted``,
    and no output or temporary file left."""
    # 600 s of simulated motion: about 3 s of work, so that every delay lands while the program
    # runs (since the parser loads no estimator, 120 s finished within the last delay).
    argv = [str(OMNICAL), "simulate", "--robot", "omr4", "--duration", "600", "--seed", "1",
            "-o", str(tmp_path / "run.mcap"), "--quiet"]
    startup = _startup_s()
    for delay in (0.05, 0.15, 0.3, 0.6, 1.0, 1.5):
        for _attempt in range(3):
            proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True)
            time.sleep(startup + delay)
            proc.send_signal(signal.SIGINT)
            _out, err = proc.communicate(timeout=300)
            if "init_import_site" not in err:
                break
            startup *= 1.5  # the signal came during the interpreter's own start-up: later
        assert proc.returncode == 130, (delay, startup, err)
        assert err == "omnical: interrupted\n", (delay, err)
        assert list(tmp_path.iterdir()) == [], delay


def test_interrupts_in_process_restore_the_callers_handler(tmp_path: Path) -> None:
    before = signal.getsignal(signal.SIGINT)
    assert main(["info", str(mcap(tmp_path))]) == 0
    assert signal.getsignal(signal.SIGINT) is before


def test_the_robot_file_round_trip_is_unchanged_by_the_stricter_reader(tmp_path: Path) -> None:
    path = robot_yaml(tmp_path)
    cal = Calibration.from_yaml(path)
    assert cal.noise is not None and cal.noise.slip == 0.01
    assert cal.robot == OMR4
    out = tmp_path / "again.yaml"
    cal.write(out)
    assert Calibration.from_yaml(out).to_dict() == cal.to_dict()
    assert json.loads(json.dumps(cal.to_dict()))["noise"]["estimated"] is True
