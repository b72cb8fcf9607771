"""``omnical simulate``: write a simulated log (MCAP or CSV) and the truth behind it.

Without ``--truth`` a true robot is drawn around the nominal one from the seed and written
beside the log as ``RUN.truth.yaml`` (a calibration file). The same arguments and seed give the
same bytes. The seed feeds one ``numpy.random.SeedSequence`` whose three children draw the
truth, the trajectory and the simulation, so giving ``--truth`` does not change the noise.
"""

from __future__ import annotations

import argparse
import math
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from calib._typing import Array, PathLike
from calib.cli.common import (
    Progress,
    check_memory,
    command_inputs,
    emit_json,
    finite_float,
    guarded_outputs,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
)
from calib.errors import InputError
from calib.robot import Calibration, load_robot
from calib.runlog import RunLog
from sim.kinematic import DRIVES, SlipSettings
from sim.sensors import (
    MODES,
    EncoderSettings,
    GyroSettings,
    MocapSettings,
    SensorSettings,
    SimResult,
    simulate_run,
    wrap_counter,
)
from sim.trajectories import TRAJECTORY_NAMES, Trajectory, make_trajectory, waypoints
from sim.truth import draw_truth


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand to the ``omnical`` parser."""
    p = subparsers.add_parser(
        "simulate", help="simulate a calibration run (MCAP or CSV log plus its truth)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robot", required=True, metavar="NOMINAL",
                   help="nominal robot: YAML robot/calibration file or preset (omr4, "
                        "optiodom-omni3)")
    p.add_argument("--truth", metavar="TRUE.yaml",
                   help="true robot (robot or calibration file); default: drawn from the seed "
                        "and written as RUN.truth.yaml")
    p.add_argument("--trajectory", default="exciting", choices=TRAJECTORY_NAMES,
                   help="commanded motion (default: exciting)")
    p.add_argument("--waypoints", metavar="FILE",
                   help="drive a waypoint list instead: rows 'x y v omega' (m, m, m/s, rad/s), "
                        "comma or space separated, '#' comments")
    p.add_argument("--waypoint-accel", type=positive_float("--waypoint-accel", at_most=100.0),
                   default=0.5, metavar="MPS2",
                   help="speed-ramp acceleration between waypoints, m/s^2 (default 0.5; "
                        "'omnical plan' writes the one its plan needs in the waypoint header)")
    p.add_argument("--duration", type=positive_float("--duration"), required=True, metavar="S",
                   help="run length in s")
    p.add_argument("--seed", type=nonnegative_int("--seed"), required=True, metavar="N",
                   help="random seed")
    p.add_argument("--mode", default="kinematic", choices=MODES, help="motion model")
    p.add_argument("--drive", default="body", choices=DRIVES,
                   help="kinematic mode: the body follows the command (body) or the wheels follow "
                        "the nominal inverse kinematics (wheels)")
    p.add_argument("--format", dest="fmt", choices=("mcap", "csv"),
                   help="log format (default: mcap for a .mcap output, else csv)")
    p.add_argument("-o", "--output", required=True, metavar="RUN.mcap",
                   help="output log (.mcap file, or a folder for csv)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")

    g = p.add_argument_group("truth drawing (without --truth)")
    g.add_argument("--skew-max-deg", type=nonnegative_float("--skew-max-deg", 40), default=3.0,
                   help="skew scatter +- deg (3)")
    g.add_argument("--radius-frac", type=nonnegative_float("--radius-frac", 0.9), default=0.02,
                   help="radius scatter +- (0.02)")
    g.add_argument("--arm-frac", type=nonnegative_float("--arm-frac", 0.9), default=0.02,
                   help="arm scatter +- (0.02)")
    g.add_argument("--mocap-offset-mm", type=nonnegative_float("--mocap-offset-mm", 1e6),
                   default=0.0, help="mocap marker offset scatter +- mm in x and y (0)")
    g.add_argument("--mocap-offset-deg", type=nonnegative_float("--mocap-offset-deg", 360),
                   default=0.0, help="mocap marker yaw scatter +- deg (0)")

    s = p.add_argument_group("sensors")
    s.add_argument("--encoder-rate", type=positive_float("--encoder-rate", 1e5, at_least=1e-3),
                   default=100.0, metavar="HZ", help="encoder rate (100)")
    s.add_argument("--counter-bits", type=int, choices=(16, 32),
                   help="counter register width, applied when writing CSV counters")
    s.add_argument("--mocap-rate", type=positive_float("--mocap-rate", 1e5, at_least=1e-3),
                   default=100.0, metavar="HZ", help="mocap rate (100)")
    s.add_argument("--no-mocap", action="store_true", help="no ground truth in the log")
    s.add_argument("--mocap-noise-mm", type=nonnegative_float("--mocap-noise-mm", 1e6), default=0.5,
                   help="mocap position noise std per axis, mm (0.5)")
    s.add_argument("--mocap-noise-deg", type=nonnegative_float("--mocap-noise-deg", 360),
                   default=0.1, help="mocap yaw noise std, deg (0.1)")
    s.add_argument("--mocap-latency-ms", type=finite_float("--mocap-latency-ms", 1e6), default=0.0,
                   help="mocap latency: a sample stamped t measures t - latency (0)")
    s.add_argument("--mocap-dropout", type=float, default=0.0, metavar="P",
                   help="probability of a missing mocap sample (0)")
    s.add_argument("--mocap-outliers", type=float, default=0.0, metavar="P",
                   help="probability of a mocap outlier (0)")
    s.add_argument("--gyro", action="store_true", help="add a yaw-rate gyro")
    s.add_argument("--gyro-rate", type=positive_float("--gyro-rate", 1e5, at_least=1e-3),
                   default=200.0, metavar="HZ", help="gyro rate (200)")
    s.add_argument("--gyro-noise", type=nonnegative_float("--gyro-noise", 1e3), default=0.002,
                   metavar="RADPS", help="gyro white noise std, rad/s (0.002)")
    s.add_argument("--gyro-bias", type=finite_float("--gyro-bias", 1e3), default=0.0,
                   metavar="RADPS", help="gyro bias, rad/s (0)")

    w = p.add_argument_group("wheel-ground contact")
    w.add_argument("--slip", type=nonnegative_float("--slip", 10), default=0.0, metavar="SIGMA",
                   help="white slip std per integration step, relative (0)")
    w.add_argument("--wheel-walk", type=nonnegative_float("--wheel-walk", 10), default=0.0,
                   metavar="RAD_PER_SQRT_S",
                   help="additive random walk of each wheel's angle, rad/sqrt(s) (the real "
                        "OptiOdom wheels: about 0.066); default 0")
    w.add_argument("--slip-bursts", type=nonnegative_float("--slip-bursts", 1e3), default=0.0,
                   metavar="RATE_HZ", help="mean rate of slip bursts, 1/s (0)")
    w.add_argument("--burst-slip", type=nonnegative_float("--burst-slip", 10), default=0.3,
                   metavar="SIGMA", help="slip std of a burst, relative (0.3)")
    w.add_argument("--burst-duration", type=positive_float("--burst-duration", 1e6), default=0.3,
                   metavar="S", help="length of a burst, s (0.3)")
    w.add_argument("--ripple", type=nonnegative_float("--ripple", 0.9), default=0.0, metavar="FRAC",
                   help="rolling radius ripple amplitude, relative (0)")
    w.add_argument("--ripple-periods", type=positive_int("--ripple-periods", 10**4), default=12,
                   help="ripple periods per wheel revolution (12)")
    w.add_argument("--step-hz", type=positive_float("--step-hz", 1e5, at_least=1.0), default=1000.0,
                   help="integration rate, Hz (1000)")
    p.set_defaults(func=run)


#: Largest magnitude of each waypoint column: x, y (m), v (m/s), omega (rad/s).
WAYPOINT_LIMITS = (1e4, 1e4, 100.0, 1e3)


def read_waypoints(path: PathLike) -> Array:
    """Waypoint rows ``[x, y, v, omega]`` from a text file (comma or space separated).

    A first line that is not numeric is taken as a header; ``#`` starts a comment.

    Raises
    ------
    InputError
        If the file cannot be read, a row is not four numbers, or a value is not finite or
        beyond :data:`WAYPOINT_LIMITS`.
    """
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read waypoint file ({exc})") from exc
    rows: list[list[float]] = []
    for i, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [x for x in re.split(r"[,\s]+", line) if x]
        try:
            vals = [float(x) for x in parts]
        except ValueError:
            if not rows:
                continue  # header
            raise InputError(f"{p}: line {i}: expected four numbers x y v omega, got "
                             f"{line!r}") from None
        if len(vals) != 4:
            raise InputError(f"{p}: line {i}: expected four numbers x y v omega, got "
                             f"{len(vals)}")
        for value, limit, what in zip(vals, WAYPOINT_LIMITS, ("x", "y", "v", "omega"),
                                      strict=True):
            if not (math.isfinite(value) and abs(value) <= limit):
                raise InputError(f"{p}: line {i}: {what} = {value:g}; expected a finite number "
                                 f"of at most {limit:g} in magnitude")
        rows.append(vals)
    if len(rows) < 2:
        raise InputError(f"{p}: a waypoint file needs at least two rows x y v omega")
    return np.array(rows)


def _settings(args: argparse.Namespace) -> tuple[SensorSettings, SlipSettings]:
    enc = EncoderSettings(rate_hz=args.encoder_rate, counter_bits=args.counter_bits)
    moc = MocapSettings(rate_hz=args.mocap_rate, sigma_pos_m=args.mocap_noise_mm / 1000.0,
                        sigma_yaw_deg=args.mocap_noise_deg,
                        latency_s=args.mocap_latency_ms / 1000.0,
                        dropout_prob=args.mocap_dropout, outlier_prob=args.mocap_outliers,
                        enabled=not args.no_mocap)
    gyro = GyroSettings(rate_hz=args.gyro_rate, sigma_radps=args.gyro_noise,
                        bias_radps=args.gyro_bias) if args.gyro else None
    slip = SlipSettings(slip_sigma=args.slip, burst_rate_hz=args.slip_bursts,
                        burst_duration_s=args.burst_duration, burst_slip_sigma=args.burst_slip,
                        ripple_frac=args.ripple, ripple_periods_per_rev=args.ripple_periods,
                        wheel_walk=args.wheel_walk)
    return SensorSettings(encoder=enc, mocap=moc, gyro=gyro), slip


def log_to_write(log: RunLog, fmt: str) -> RunLog:
    """The run as the writer should store it: for CSV with ``meta["counter_bits"]`` set, the
    ticks become what a register of that width holds (unsigned, :func:`sim.sensors.wrap_counter`).

    ``calib.io``'s CSV writer stores ticks as given and its reader unwraps them with
    ``counter_bits``; this wrapped copy exists only to be written.
    """
    bits = log.meta.get("counter_bits")
    if fmt != "csv" or not bits:
        return log
    return replace(log, ticks=wrap_counter(log.ticks, int(bits)).astype(float))


#: Bytes the simulator holds per sample of each stream (the sampled poses, wheel angles, noise
#: draws, the log and the writer's merge order, as float64 and int64 arrays), and per
#: integration step in dynamic mode; an upper bound of what a run of that size allocates.
BYTES_PER_SAMPLE = {"encoder": 8 * 20, "mocap": 8 * 36, "gyro": 8 * 10}
BYTES_PER_DYNAMIC_STEP = 8 * 16


def memory_needed(args: argparse.Namespace) -> float:
    """Bytes a run with these arguments will allocate at its peak (an upper estimate)."""
    rates = {"encoder": args.encoder_rate, "mocap": 0.0 if args.no_mocap else args.mocap_rate,
             "gyro": args.gyro_rate if args.gyro else 0.0}
    per_s = sum(BYTES_PER_SAMPLE[k] * r for k, r in rates.items())
    if args.mode == "dynamic":
        per_s += BYTES_PER_DYNAMIC_STEP * args.step_hz
    return float(args.duration) * per_s


def truth_path(output: PathLike) -> Path:
    """Where the drawn truth goes: ``RUN.truth.yaml`` beside the log ``RUN.mcap`` or ``RUN/``."""
    out = Path(output)
    stem = out.stem if out.suffix == ".mcap" else out.name
    return out.with_name(f"{stem}.truth.yaml")


def run(args: argparse.Namespace) -> int:
    """Run ``omnical simulate`` from parsed arguments; returns the exit code.

    The log and the drawn truth are written together (both or neither), never over an input;
    a run that would not fit in memory is refused before it starts, with its size.
    """
    progress = Progress(quiet=args.quiet)
    out = Path(args.output)
    fmt = args.fmt or ("mcap" if out.suffix == ".mcap" else "csv")
    if fmt == "mcap" and out.suffix != ".mcap":
        raise InputError(f"{out}: an MCAP log must end in .mcap")
    if fmt == "csv" and out.suffix == ".mcap":
        raise InputError(f"{out}: a CSV log is a folder, not a .mcap file")
    if fmt == "mcap" and args.counter_bits:
        progress.log("simulate: note: --counter-bits only changes CSV counters; MCAP joint "
                     "positions are unwrapped angles")
    check_memory(memory_needed(args), f"a {args.duration:g} s run")
    inputs = command_inputs((), (args.robot, args.truth, args.waypoints))
    with guarded_outputs(inputs) as outputs:
        staged_log = outputs.file(out) if fmt == "mcap" else outputs.folder(out)
        truth_file = None if args.truth else truth_path(out)
        staged_truth = outputs.file(truth_file) if truth_file is not None else None
        nominal = load_robot(args.robot)
        sensors, slip = _settings(args)
        truth_rng, traj_rng, sim_rng = (np.random.default_rng(s)
                                        for s in np.random.SeedSequence(args.seed).spawn(3))
        if args.truth:
            truth = Calibration.from_yaml(args.truth)
        else:
            truth = draw_truth(nominal, truth_rng, args.skew_max_deg, args.radius_frac,
                               args.arm_frac, args.mocap_offset_mm / 1000.0,
                               args.mocap_offset_deg)
        if args.waypoints:
            traj: Trajectory = waypoints(read_waypoints(args.waypoints), args.waypoint_accel)
        else:
            traj = make_trajectory(args.trajectory, args.duration, traj_rng)
        progress.log(f"simulate: {traj.name}, {args.duration:g} s, {args.mode} mode, "
                     f"seed {args.seed}")
        res = simulate_run(nominal, truth, traj, args.duration, sim_rng, sensors, slip,
                           mode=args.mode, drive=args.drive, step_hz=args.step_hz,
                           name=out.stem if out.suffix == ".mcap" else out.name)
        from calib.io import write_log  # the log writers load when the command runs

        staged = write_log(staged_log, log_to_write(res.log, fmt), nominal, fmt)
        files = [out / f.relative_to(staged_log) if fmt == "csv" else out for f in staged]
        if staged_truth is not None and truth_file is not None:
            truth.write(staged_truth)
            files.append(truth_file)
    for f in files:
        progress.log(f"simulate: wrote {f}")
    if args.json:
        emit_json(summary(res, files, args.seed, truth_file is not None))
    return 0


def summary(res: SimResult, files: list[Path], seed: int, truth_drawn: bool) -> dict[str, Any]:
    """The ``--json`` summary of a simulated run."""
    log = res.log
    return {
        "files": [str(f) for f in files],
        "seed": seed,
        "truth": "drawn" if truth_drawn else "given",
        "trajectory": res.trajectory.name,
        "mode": res.mode,
        "drive": res.drive,
        "duration_s": log.duration,
        "encoder_samples": int(log.enc_t.size),
        "mocap_samples": int(log.gt_t.size),
        "gyro_samples": int(log.gyro_t.size),
        "wheels": [{"name": w.name, "skew_deg": w.skew_deg, "radius_m": w.radius_m,
                    "arm_m": w.arm_m} for w in res.truth.robot.wheels],
        "mocap_extrinsic": {"x_m": res.truth.mocap_extrinsic.x_m,
                            "y_m": res.truth.mocap_extrinsic.y_m,
                            "yaw_deg": res.truth.mocap_extrinsic.yaw_deg},
    }
