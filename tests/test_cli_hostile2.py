"""Issue 18, second round of hostile input: sizes, signals, exit 70s, leftovers, odom details.

One table (:data:`ROWS`) holds every case with its exit code and the one line it prints, run
in-process as :mod:`test_cli_bad_input` runs its own (nothing written, nothing left behind);
the size cases also run as subprocesses under an address-space limit (``RLIMIT_AS``) and must
be refused within seconds using well under it. SIGTERM lands at random moments on ``odom``,
``plan`` and ``validate --workers 2``: exit 143 (or 130), one line, no file and no process
left behind.
"""

from __future__ import annotations

import errno
import json
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_cli_bad_input import (
    OMNICAL,
    Row,
    check_row,
    mcap,
    robot_yaml,
    simulated_log,
    synthetic_run,
)

from calib._files import Outputs, atomic_write
from calib.cli.main import main
from calib.odometry import GyroNoise, OdometryConfig, run_odometry
from calib.plausibility import DataWarning
from calib.robot import Calibration, Robot
from sim.validation import load_scenario, prepare_results_dir

OMR4 = Robot.nominal_omr4()
SMALL = "duration_s: 4\nheld_out_s: 2\nmodels: [shared]\n"


# ---------------------------------------------------------------------- builders
def scenario_file(tmp: Path, text: str = SMALL, name: str = "sc.yaml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


def started_batch(tmp: Path, scenario: Path | None = None, seed: int = 1) -> Path:
    """A results folder as ``validate`` starts it (its record and an empty ``robots/``)."""
    sc = scenario or scenario_file(tmp)
    out = tmp / "res"
    prepare_results_dir(out, load_scenario(sc), seed, False)
    return out


def _resume(tmp: Path, edit_row: str | None = None, batch_text: str | None = None) -> list[str]:
    sc = scenario_file(tmp)
    out = started_batch(tmp, sc)
    if edit_row is not None:
        (out / "robots" / "p000-r000000.json").write_text(edit_row)
    if batch_text is not None:
        (out / "batch.json").write_text(batch_text)
    return ["validate", "--scenario", str(sc), "--robots", "1", "--seed", "1", "--workers",
            "1", "-o", str(out), "--resume", "--quiet"]


def _validate(tmp: Path, *extra: str, scenario: str = SMALL) -> list[str]:
    return ["validate", "--scenario", str(scenario_file(tmp, scenario)), "--robots", "1",
            "--seed", "1", "-o", str(tmp / "res"), "--quiet", *extra]


def _plan(tmp: Path, *extra: str) -> list[str]:
    return ["plan", "--robot", "omr4", "-o", str(tmp / "plan"), "--quiet", *extra]


def _loop(tmp: Path, name: str = "loop.yaml") -> Path:
    """A symbolic link that points at itself."""
    link = tmp / name
    link.symlink_to(link.name)
    return link


def _non_utf8(tmp: Path) -> Path:
    path = Path(os.fsdecode(bytes(tmp) + b"/cal\xff.yaml"))
    path.write_text(robot_yaml(tmp).read_text())
    return path


def _scenario_as_output(tmp: Path) -> list[str]:
    """A batch's scenario file copied into its results folder, named like its summary."""
    out = started_batch(tmp, scenario_file(tmp))
    sc = scenario_file(out, name="summary.json")
    return ["validate", "--scenario", str(sc), "--robots", "1", "--seed", "1", "--workers",
            "1", "-o", str(out), "--resume", "--quiet"]


#: The size cases: refused before any work, also under an address-space limit.
SIZE_ROWS = [
    Row("validate-mocap-rate-1e7-in-the-scenario",
        lambda t: _validate(t, scenario=SMALL + "mocap_rate_hz: 1.0e7\n"), 2,
        r"mocap_rate_hz must be at most 10000, got 10000000\.0"),
    Row("validate-encoder-rate-in-a-sweep",
        lambda t: _validate(t, scenario=SMALL + "sweep: {parameter: run_length, values: "
                                                "[10, 1.0e9]}\n"), 2,
        r"duration_s must be at most 86400, got 1000000000\.0"),
    Row("validate-robots-999999999999",
        lambda t: ["validate", "--robots", "999999999999", "--seed", "1", "-o",
                   str(t / "res")], 2, r"--robots must be a positive integer, at most 100000"),
    Row("validate-robots-times-sweep-points",
        lambda t: ["validate", "--scenario", str(scenario_file(
            t, SMALL + "sweep: {parameter: slip, values: " + str([0.01] * 11) + "}\n")),
                   "--robots", "100000", "--seed", "1", "-o", str(t / "res")], 2,
        r"robots times sweep points \(11\) must be at most 1e\+06, got 1\.1e\+06"),
    Row("validate-memory-of-one-robot",
        lambda t: _validate(t, "--workers", "1", scenario=SMALL.replace("duration_s: 4",
                                                                        "duration_s: 80000")
                            + "mocap_rate_hz: 10000\n"), 2,
        r"one robot of scenario 'custom' needs about 2\.\d+ TiB of memory, more than the .* "
        r"available"),
    Row("calibrate-gyro-step-1e-9",
        lambda t: ["calibrate", str(mcap(t)), "--robot", "omr4", "--fixes", str(t / "f.csv"),
                   "--gyro", "--gyro-step", "1e-9", "-o", str(t / "c.yaml")], 2,
        r"--gyro-step must be at least 0\.001, at most 1000, got '1e-9'"),
    Row("plan-duration-1e9", lambda t: _plan(t, "--reference", "mocap", "--duration", "1e9"),
        2, r"--duration must be between 1 and 3600, got 1e\+09"),
    Row("plan-fixes-runs-1000000",
        lambda t: _plan(t, "--reference", "fixes", "--runs", "1000000"), 2,
        r"--runs must be at most 64, got 1e\+06"),
    Row("plan-evals-1e9", lambda t: _plan(t, "--reference", "mocap", "--evals", "1000000000"),
        2, r"--evals must be at most 10000, got 1e\+09"),
    Row("plan-memory-of-its-bound",
        lambda t: _plan(t, "--reference", "mocap", "--mocap-rate", "10000", "--duration",
                        "3600"), 2,
        r"a bound of 3600 s of motion needs about 1\d\d GiB of memory, more than the"),
    Row("plan-target-memory",
        lambda t: _plan(t, "--reference", "mocap", "--mocap-rate", "10000", "--target-std",
                        "skew_deg=1e-9", "--max-duration", "86400"), 2,
        r"a bound of 86400 s of motion needs about 3\.\d+ TiB of memory"),
]

ROWS = [
    *SIZE_ROWS,
    # ---- item 6: each was exit 70
    Row("validate-scheduler-tls",
        lambda t: _validate(t, "--scheduler", "tls://127.0.0.1:1"), 2,
        r"--scheduler tls://127\.0\.0\.1:1: TLS needs a security configuration"),
    Row("validate-scheduler-inproc", lambda t: _validate(t, "--scheduler", "inproc://x"), 2,
        r"--scheduler inproc://x: an in-process address is not reachable"),
    Row("validate-scheduler-http",
        lambda t: _validate(t, "--scheduler", "http://127.0.0.1:1"), 2,
        r"--scheduler http://127\.0\.0\.1:1: that is the dashboard's address"),
    Row("validate-scheduler-without-port",
        lambda t: _validate(t, "--scheduler", "tcp://127.0.0.1"), 2,
        r"expected tcp://HOST:PORT with a port 1-65535"),
    Row("validate-scheduler-tcp-refused-names-the-address",
        lambda t: _validate(t, "--scheduler", "tcp://127.0.0.1:1"), 2,
        r"--scheduler tcp://127\.0\.0\.1:1: cannot connect to 127\.0\.0\.1 port 1 "
        r"\(Connection refused\)"),
    Row("validate-resume-truncated-row", lambda t: _resume(t, '{"point": 0, "rob'), 2,
        r"robots/p000-r000000\.json: not a readable robot row .*delete it to compute that "
        r"robot again"),
    Row("validate-resume-empty-row", lambda t: _resume(t, ""), 2,
        r"p000-r000000\.json: not a readable robot row"),
    Row("validate-resume-mis-shaped-row", lambda t: _resume(t, "[1, 2]"), 2,
        r"p000-r000000\.json: not the row of robot file p000-r000000\.json"),
    Row("validate-resume-row-of-another-robot",
        lambda t: _resume(t, '{"point": 0, "robot": 7}'), 2,
        r"p000-r000000\.json: not the row of robot file"),
    Row("validate-resume-truncated-batch-json", lambda t: _resume(t, None, '{"scenario": {'), 2,
        r"res: not a validate results folder \(no readable batch\.json"),
    Row("validate-resume-empty-batch-json", lambda t: _resume(t, None, ""), 2,
        r"res: not a validate results folder"),
    Row("validate-resume-mis-shaped-batch-json", lambda t: _resume(t, None, "[]"), 2,
        r"res/batch\.json: not the record of a validate batch"),
    Row("plan-slip-1e6", lambda t: _plan(t, "--reference", "mocap", "--slip", "1e6"), 2,
        r"--slip must be between 0 and 1, got 1e\+06"),
    Row("plan-max-extent-1e9",
        lambda t: _plan(t, "--reference", "mocap", "--max-extent", "1e9"), 2,
        r"--max-extent must be between 0\.1 and 100, got 1e\+09"),
    Row("plan-max-extent-1e-6",
        lambda t: _plan(t, "--reference", "mocap", "--max-extent", "1e-6"), 2,
        r"--max-extent must be between 0\.1 and 100, got 1e-06"),
    Row("plan-mocap-sigma-in-metres-read-as-mm",
        lambda t: _plan(t, "--reference", "mocap", "--mocap-sigma-mm", "1e5"), 2,
        r"--mocap-sigma-mm must be between 0\.0001 and 1000, got 100000"),
    Row("odom-o-through-a-symlink-loop",
        lambda t: ["odom", str(mcap(t)), "--robot", "omr4", "-o", str(_loop(t, "o.mcap"))], 2,
        r"o\.mcap: a symbolic-link loop \(too many levels of symbolic links\)"),
    Row("odom-o-folder-through-a-symlink-loop",
        lambda t: ["odom", str(mcap(t)), "--robot", "omr4", "-o", str(_loop(t, "d") / "x")],
        2, r"d/x: a symbolic-link loop"),
    Row("calibrate-o-through-a-symlink-loop",
        lambda t: ["calibrate", str(mcap(t)), "--robot", "omr4", "-o", str(_loop(t)),
                   "--quiet"], 2, r"loop\.yaml: a symbolic-link loop"),
    Row("export-o-through-a-symlink-loop",
        lambda t: ["export", str(robot_yaml(t)), "--to", "omni-wheel-drive-controller", "-o",
                   str(_loop(t))], 2, r"loop\.yaml: a symbolic-link loop"),
    Row("validate-o-through-a-symlink-loop",
        lambda t: ["validate", "--robots", "1", "--seed", "1", "-o", str(_loop(t, "res"))], 2,
        r"res: a symbolic-link loop"),
    # (export of a calibration whose path holds a non-UTF-8 byte works: see
    # test_export_names_a_non_utf8_calibration_path_escaped)
    # ---- item 7: a plan that cannot determine the calibration is exit 1 (see the slow test)
    # ---- item 8: inputs are never outputs
    Row("validate-scenario-file-named-like-an-output", _scenario_as_output, 2,
        r"res/summary\.json: is an input of this command, and the batch in .*res would write "
        r"over it"),
    # ---- item 9 (odom)
    Row("odom-empty-imu-topic",
        lambda t: ["odom", str(mcap(t)), "--robot", "omr4", "-o", str(t / "o.mcap"),
                   "--imu-topic", ""], 2, r"--imu-topic must be a topic name such as /imu, "
                                          r"got ''"),
    Row("calibrate-blank-pose-topic",
        lambda t: ["calibrate", str(mcap(t)), "--robot", "omr4", "-o", str(t / "c.yaml"),
                   "--pose-topic", " "], 2, r"--pose-topic must be a topic name"),
]


@pytest.mark.parametrize("row", ROWS, ids=[r.id for r in ROWS])
def test_every_case_gets_its_exit_code_and_one_line(
        row: Row, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert check_row(row, tmp_path, capsys) == ""


# ---------------------------------------------------------------------- sizes under a limit
#: Address space the refusals run in: the interpreter with numpy, scipy, gtsam and dask
#: imported takes about 0.9 GB of address space (measured: each refusal passes under
#: `ulimit -v 1000000`); 1.5 GB leaves room and is far below what the work would need.
ADDRESS_SPACE = 1536 * 2**20


def _limited() -> None:  # pragma: no cover - runs in the child
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


#: Sizes within the flags' ranges that only the memory check refuses under the limit.
LIMITED_ROWS = [
    Row("plan-600-s-at-1-khz-mocap",
        lambda t: _plan(t, "--reference", "mocap", "--mocap-rate", "1000", "--duration", "600"),
        2, r"a bound of 600 s of motion needs about 2\.\d+ GiB of memory, more than the "
           r"\d+ MiB available"),
    Row("validate-an-hour-at-1-khz-mocap",
        lambda t: _validate(t, "--workers", "1", scenario=SMALL.replace(
            "duration_s: 4", "duration_s: 3600") + "mocap_rate_hz: 1000\n"), 2,
        r"one robot of scenario 'custom' needs about 1\d\.\d GiB of memory, more than the "
        r"\d+ MiB available"),
]


@pytest.mark.slow
@pytest.mark.parametrize("row", SIZE_ROWS + LIMITED_ROWS, ids=[r.id for r in
                                                               SIZE_ROWS + LIMITED_ROWS])
def test_sizes_are_refused_fast_and_small_under_an_address_space_limit(
        row: Row, tmp_path: Path) -> None:
    """Each size refusal as a real process limited to 1.5 GB of address space: exit 2 and
    its line within a few seconds, its peak resident memory under 1 GB (its own
    ``ru_maxrss``, from ``wait4``)."""
    argv = row.setup(tmp_path)
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "calib.cli.main", *argv],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_limited)
    _pid, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t0
    assert proc.stderr is not None and proc.stdout is not None
    err, out = proc.stderr.read(), proc.stdout.read()
    proc.returncode = os.waitstatus_to_exitcode(status)
    lines = err.splitlines()
    assert proc.returncode == row.code, err
    assert len(lines) == 1 and re.search(row.pattern, lines[0]), err
    assert out == ""
    assert seconds < 30, seconds  # about 3 s on an idle machine: the interpreter's start-up
    assert usage.ru_maxrss < 2**20, usage.ru_maxrss  # KiB: under 1 GiB resident
    assert not (tmp_path / "res").exists() and not (tmp_path / "plan").exists()


# ---------------------------------------------------------------------- --json errors
JSON_CASES = [
    ("odom", lambda t: ["odom", str(mcap(t)), "--robot", "omr4", "-o", str(t / "o.mcap"),
                        "--imu-topic", "", "--json"], 2),
    ("calibrate", lambda t: ["calibrate", str(t / "missing.mcap"), "--robot", "omr4", "-o",
                             str(t / "c.yaml"), "--json"], 2),
    ("validate", lambda t: _validate(t, "--scheduler", "inproc://x", "--json"), 2),
    ("plan", lambda t: _plan(t, "--reference", "mocap", "--slip", "1e6", "--json"), 2),
    ("export", lambda t: ["export", str(robot_yaml(t)), "--to", "omni-wheel-drive-controller",
                          "-o", str(_loop(t)), "--json"], 2),
    ("simulate", lambda t: ["simulate", "--robot", "omr4", "--duration", "-1", "--seed", "1",
                            "-o", str(t / "r.mcap"), "--json"], 2),
    ("usage-error", lambda t: ["plan", "--json", "--no-such-flag"], 2),
]


@pytest.mark.parametrize("case", JSON_CASES, ids=[c[0] for c in JSON_CASES])
def test_with_json_an_error_prints_its_reason_on_stdout(
        case: tuple, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _name, setup, code = case
    argv = setup(tmp_path)
    capsys.readouterr()
    try:
        got = main(argv)
    except SystemExit as exc:  # usage errors leave parse_args as SystemExit(2)
        got = int(exc.code or 0)
    captured = capsys.readouterr()
    assert got == code, captured.err
    doc = json.loads(captured.out)
    assert set(doc) == {"error", "exit"} and doc["exit"] == code
    line = captured.err.strip().splitlines()[-1]
    assert doc["error"] and doc["error"] in line, (doc, line)


def test_without_json_an_error_prints_nothing_on_stdout(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    assert main(_plan(tmp_path, "--reference", "mocap", "--slip", "1e6")) == 2
    assert capsys.readouterr().out == ""


# ---------------------------------------------------------------------- leftovers
def test_a_failed_batch_leaves_no_folder_and_the_rerun_is_accepted(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """validate that fails with exit 2 after it made its folder (an unreachable scheduler)
    leaves nothing, so the same command again is not refused as 'not empty'; a folder that a
    SIGKILL left with just its record and an empty robots/ is started afresh."""
    argv = _validate(tmp_path, "--scheduler", "tcp://127.0.0.1:1")
    assert main(argv) == 2
    assert not (tmp_path / "res").exists()
    assert main(argv) == 2
    assert "Connection refused" in capsys.readouterr().err.splitlines()[-1]
    work = tmp_path / "killed"
    work.mkdir()
    out = started_batch(work)
    assert sorted(p.name for p in out.iterdir()) == ["batch.json", "robots"]
    assert prepare_results_dir(out, load_scenario(work / "sc.yaml"), 9, False) == set()
    assert json.loads((out / "batch.json").read_text())["seed"] == 9


def test_a_full_disk_names_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "summary.json"

    class Full:
        def __init__(self, fd: int, mode: str) -> None:
            os.close(fd)

        def __enter__(self) -> Full:
            return self

        def __exit__(self, *exc: object) -> None:
            return None

        def write(self, text: str) -> None:
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fdopen", Full)
    with pytest.raises(Exception, match=re.escape(f"{target}: No space left on device; "
                                                  "nothing was written")):
        with atomic_write(target) as fh:
            fh.write("{}")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []
    # a writer's own full disk (no file name in the error) inside a transaction
    with pytest.raises(Exception, match=r"out\.bin: No space left on device while writing"):
        with Outputs() as out:
            out.file(tmp_path / "out.bin")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- odom details
def test_a_gyro_outside_the_encoder_span_is_a_warning_naming_both_spans() -> None:
    run = synthetic_run()
    late = run.enc_t[-1] + 100.0 + np.arange(50) * 0.01
    run = replace(run, gyro_t=late, gyro_z=np.zeros(late.size))
    config = OdometryConfig.from_calibration(Calibration(OMR4), consider=False,
                                             slip_sigma=0.01, gyro=GyroNoise())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_odometry(run, config)
    texts = [str(w.message) for w in caught if issubclass(w.category, DataWarning)]
    assert len(texts) == 1, texts
    assert re.search(r"none of its 50 gyro samples \(10\d\.\d{3}-10\d\.\d{3} s\) lies within "
                     r"the encoders' span \(0\.000-3\.990 s\): the gyro is not used", texts[0])


# ---------------------------------------------------------------------- item 7
def test_a_plan_that_cannot_determine_the_calibration_is_exit_1_named(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A 100 m extent (the largest allowed) on a 5 s mocap excitation: its pattern cannot be
    driven within the volume's scale, and the bound says so (a skew std of hundreds of deg)."""
    code = main(_plan(tmp_path, "--reference", "mocap", "--max-extent", "100", "--duration",
                      "5", "--evals", "1"))
    err = capsys.readouterr().err.splitlines()
    assert code == 1, err
    assert len(err) == 1 and re.search(
        r"this mocap plan cannot determine the calibration: predicted std skew_1_deg \d+.*"
        r"\(more than 10 natural units", err[0]), err
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- SIGTERM
def _startup_s() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - t0


def _children(pid: int) -> set[int]:
    """Every descendant of ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat_line = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat_line.rsplit(")", 1)[1].split()[1])
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = {c for c, pp in parents.items() if pp == p}
        out |= kids
        todo += list(kids)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _sigterm_at(argv: list[str], folder: Path, delay: float, wait_children: bool = False
                ) -> tuple[int, str, set[int]]:
    proc = subprocess.Popen([str(OMNICAL), *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=folder)
    kids: set[int] = set()
    t_end = time.perf_counter() + delay
    while time.perf_counter() < t_end or (wait_children and not kids and
                                          time.perf_counter() < t_end + 20):
        kids |= _children(proc.pid)
        if wait_children and kids and time.perf_counter() >= t_end:
            break
        time.sleep(0.05)
    kids |= _children(proc.pid)
    proc.send_signal(signal.SIGTERM)
    _out, err = proc.communicate(timeout=60)
    return proc.returncode, err, kids


@pytest.fixture(scope="module")
def long_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_log(tmp_path_factory.mktemp("log"), "long.mcap", 120, 2)


def _check_terminated(code: int, err: str, work: Path, kids: set[int],
                      keep: tuple[str, ...] = ()) -> None:
    assert code in (143, 130), (code, err)
    assert err in ("omnical: terminated\n", "omnical: interrupted\n"), err
    left = sorted(p.name for p in work.iterdir() if p.name not in keep)
    assert left == [], left
    deadline = time.perf_counter() + 5
    while any(_alive(k) for k in kids) and time.perf_counter() < deadline:
        time.sleep(0.1)
    assert not [k for k in kids if _alive(k)], kids


@pytest.mark.slow
@pytest.mark.skipif(not OMNICAL.exists(), reason="the omnical console script is not installed")
def test_sigterm_on_odom_leaves_nothing(long_log: Path, tmp_path: Path) -> None:
    rng = np.random.default_rng(18)
    startup = _startup_s()
    for delay in rng.uniform(0.3, 2.5, size=2):
        # --slip given: the robot has no noise section, and the default's warning would be a
        # second line before the one the signal prints
        code, err, kids = _sigterm_at(["odom", str(long_log), "--robot", "omr4", "-o",
                                       str(tmp_path / "odom.mcap"), "--tum",
                                       str(tmp_path / "odom.tum"), "--slip", "0.01"], tmp_path,
                                      startup + float(delay))
        _check_terminated(code, err, tmp_path, kids)


@pytest.mark.slow
@pytest.mark.skipif(not OMNICAL.exists(), reason="the omnical console script is not installed")
def test_sigterm_on_plan_leaves_nothing(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    startup = _startup_s()
    for delay in rng.uniform(0.3, 3.0, size=2):
        code, err, kids = _sigterm_at(["plan", "--robot", "omr4", "--reference", "mocap",
                                       "-o", str(tmp_path / "plan"), "--quiet"], tmp_path,
                                      startup + float(delay))
        _check_terminated(code, err, tmp_path, kids)


@pytest.mark.slow
@pytest.mark.skipif(not OMNICAL.exists(), reason="the omnical console script is not installed")
def test_sigterm_on_validate_with_workers_leaves_no_worker(tmp_path: Path) -> None:
    """SIGTERM once both workers run (and at a random moment after): exit 143, one line, no
    worker left alive and no results folder (no robot was done yet)."""
    sc = scenario_file(tmp_path, "duration_s: 60\nheld_out_s: 20\n")
    rng = np.random.default_rng(7)
    for delay in rng.uniform(0.0, 1.0, size=1):
        code, err, kids = _sigterm_at(["validate", "--scenario", str(sc), "--robots", "4",
                                       "--seed", "1", "--workers", "2", "-o",
                                       str(tmp_path / "res"), "--quiet"], tmp_path,
                                      _startup_s() + float(delay), wait_children=True)
        assert len(kids) >= 2, kids
        _check_terminated(code, err, tmp_path, kids, keep=("sc.yaml",))


@pytest.mark.slow
@pytest.mark.skipif(not OMNICAL.exists(), reason="the omnical console script is not installed")
def test_workers_die_when_their_parent_is_killed(tmp_path: Path) -> None:
    """kill -9 of validate: its worker processes end with it (PR_SET_PDEATHSIG / watchdog)."""
    sc = scenario_file(tmp_path, "duration_s: 60\nheld_out_s: 20\n")
    proc = subprocess.Popen([str(OMNICAL), "validate", "--scenario", str(sc), "--robots", "4",
                             "--seed", "1", "--workers", "2", "-o", str(tmp_path / "res"),
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.perf_counter() + 30
    kids: set[int] = set()
    while len(kids) < 2 and time.perf_counter() < deadline:
        kids = _children(proc.pid)
        time.sleep(0.05)
    assert len(kids) >= 2, kids
    proc.kill()
    proc.wait(timeout=10)
    deadline = time.perf_counter() + 5
    while any(_alive(k) for k in kids) and time.perf_counter() < deadline:
        time.sleep(0.1)
    assert not [k for k in kids if _alive(k)], kids


def test_export_names_a_non_utf8_calibration_path_escaped(tmp_path: Path) -> None:
    """Issue 18 item 6 found exit 70 here; the parameter file now names the path with its
    byte escaped (the header never carries a raw byte or a line break) and parses."""
    import yaml

    out = tmp_path / "out.yaml"
    code = main(["export", str(_non_utf8(tmp_path)), "--to", "omni-wheel-drive-controller",
                 "-o", str(out)])
    assert code == 0
    text = out.read_text(encoding="utf-8")
    assert "cal\\xff.yaml" in text
    assert len(yaml.safe_load(text)) == 1
