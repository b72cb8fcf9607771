"""``omnical plan``: plan the calibration motion that minimises the Cramer-Rao bound.

``--reference mocap`` plans one excitation for a motion-capture volume; ``--reference fixes``
plans open runs between floor marks, each measured by hand at its start and end (pose fixes).
The limits come from the robot (OMR IV: its gear's input speed and its motors' continuous
torque, through the power study) or from ``--max-wheel-speed`` and ``--max-accel``.

Into PLAN_DIR (created, or merged into) go ``run_NN.waypoints.txt`` (``x y v omega`` rows for
``omnical simulate --waypoints`` or the robot's own controller), ``run_NN.tum`` (the poses to
follow, TUM at 100 Hz), ``plan.png`` and ``plan.json`` (the predicted standard deviation of
every parameter): all of them or none. With ``--target-std`` (e.g. ``skew_deg=0.01,
radius_m=2e-6``) the motion is lengthened until the bound meets the target and the time needed
is printed. Exit 0 on success, 1 if the plan cannot determine the calibration (a predicted
std beyond 10 natural units: 0.01 rad of skew, 1 % of radius or arm) or the target needs more
than ``--max-duration``, 2 on bad input (every flag within its range, and a plan too large
for this machine's memory refused before it starts).

With ``--reference fixes --gyro`` the runs also log a yaw-rate gyro (``--gyro-noise`` per
sample at ``--gyro-rate``), as ``omnical calibrate --reference fixes --gyro`` uses it: the runs
are planned for the bound with the gyro (its scale error, delay and a bias per run estimated
too, and left out of every predicted std). The same search is also run without the gyro (so
``--gyro`` takes about twice the time: 26 s against 14 s for the default 8 runs and 300 bounds),
and
beside each predicted std are printed its ratio to that plan's (what the gyro buys) and to
these runs' bound without the gyro (how much they rely on it: a plan made for the gyro turns
every run, and without the gyro its skews are some 3x worse). ``--gyro`` with ``--reference
mocap`` is bad input (the gyro is used between pose fixes only).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from calib.budget import check_count
from calib.cli.common import (
    Progress,
    command_inputs,
    deferred_argument,
    emit_json,
    estimation_defaults,
    guarded_outputs,
)
from calib.errors import InputError
from calib.robot import load_robot

if TYPE_CHECKING:
    from sim.plan import Plan

#: Default length of the mocap excitation, and the longest run of a fixes plan, s.
DEFAULT_DURATION_S = 60.0


@cache
def default_gyro_rate_hz() -> float:
    """Default rate of the gyro with ``--gyro``, Hz (the simulator's gyro; :class:`PlanNoise`
    of :mod:`sim.plan`, loaded on first use: building the parser does not load the planner)."""
    from sim.plan import PlanNoise

    return float(PlanNoise().gyro_rate_hz)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``plan`` subcommand to the ``omnical`` parser."""
    p = subparsers.add_parser(
        "plan", help="plan a calibration motion that minimises the Cramer-Rao bound",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robot", required=True, metavar="R",
                   help="nominal robot: YAML robot/calibration file or preset (omr4)")
    p.add_argument("--reference", required=True, metavar="mocap|fixes",
                   help="ground truth: mocap (every sample) or fixes (start and end of each run)")
    length = p.add_mutually_exclusive_group()
    length.add_argument("--duration", type=float, metavar="S",
                        help="mocap: length of the excitation; fixes: longest run (default 60)")
    length.add_argument("--target-std", metavar="SPEC",
                        help="lengthen the motion until the predicted std meets e.g. "
                             "skew_deg=0.01,radius_m=2e-6 (keys skew_deg, skew_<i>_deg, "
                             "radius_m, arm_m); prints the time needed")
    p.add_argument("--max-wheel-speed", type=float,
                   metavar="RADPS",
                   help="peak wheel speed, rad/s (default: the robot's drive train)")
    p.add_argument("--max-accel", type=float, metavar="MPS2",
                   help="peak acceleration (centre, and L times the yaw acceleration), m/s^2 "
                        "(default: the robot's drive train)")
    p.add_argument("--max-extent", type=float, metavar="M",
                   help="largest distance from the start: capture volume or floor, m "
                        "(default 1.5 for mocap, 4 for fixes)")
    p.add_argument("--runs", type=int, default=8, metavar="N",
                   help="fixes: number of open runs (default 8)")
    p.add_argument("--seed", type=int, default=0, metavar="N",
                   help="seed of the optimiser's restarts and the exciting baseline (0)")
    p.add_argument("--evals", type=int, default=300, metavar="N",
                   help="bounds the optimiser may compute (default 300)")
    p.add_argument("--max-duration", type=float,
                   default=1800.0, metavar="S",
                   help="with --target-std: longest total motion to plan, s (1800)")
    p.add_argument("-o", "--output", required=True, metavar="PLAN_DIR",
                   help="folder for the plan (created if missing)")
    p.add_argument("--json", action="store_true", help="print the plan summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    n = p.add_argument_group("noise the bound assumes")
    n.add_argument("--fix-sigma-mm", type=float,
                   default=2.0,
                   help="fixes: position noise of a fix per axis, mm (2)")
    n.add_argument("--fix-sigma-deg", type=float,
                   default=0.5,
                   help="fixes: heading noise of a fix, deg (0.5)")
    n.add_argument("--mocap-sigma-mm", type=float,
                   default=0.5,
                   help="mocap: position noise per axis, mm (0.5)")
    n.add_argument("--mocap-sigma-deg", type=float,
                   default=0.1,
                   help="mocap: yaw noise, deg (0.1)")
    n.add_argument("--slip", type=float, default=0.01, metavar="SIGMA",
                   help="relative white wheel slip per 1 ms (0.01)")
    n.add_argument("--wheel-walk", type=float, default=0.0, metavar="RAD_PER_SQRT_S",
                   help="additive wheel-angle random walk, rad/sqrt(s) (0)")
    n.add_argument("--encoder-rate", type=float,
                   default=100.0, metavar="HZ",
                   help="encoder rate (100)")
    n.add_argument("--mocap-rate", type=float, default=100.0,
                   metavar="HZ",
                   help="mocap rate (100)")
    n.add_argument("--gyro", action="store_true",
                   help="fixes: the runs also log a yaw-rate gyro, used between the fixes "
                        "(calibrate --reference fixes --gyro); prints what it buys")
    deferred_argument(n, "--gyro-noise", type=float, metavar="RADPS", is_default=False,
                      resolve=lambda: estimation_defaults()["gyro_noise"],
                      help="with --gyro: white noise std of a gyro sample, rad/s ({default:g})")
    deferred_argument(n, "--gyro-rate", type=float, metavar="HZ", is_default=False,
                      resolve=default_gyro_rate_hz,
                      help="with --gyro: gyro sample rate, Hz ({default:g})")
    p.set_defaults(func=run)


#: The flags checked against :data:`sim.plan.PLAN_RANGES`: flag, field, the flag's unit in
#: the field's (1000: mm of a field in m).
_RANGED_FLAGS = (("--duration", "duration_s", 1.0), ("--max-duration", "max_duration_s", 1.0),
                 ("--max-wheel-speed", "max_wheel_speed_radps", 1.0),
                 ("--max-accel", "max_accel_mps2", 1.0), ("--max-extent", "max_extent_m", 1.0),
                 ("--fix-sigma-mm", "fix_sigma_pos_m", 1e3),
                 ("--fix-sigma-deg", "fix_sigma_yaw_deg", 1.0),
                 ("--mocap-sigma-mm", "mocap_sigma_pos_m", 1e3),
                 ("--mocap-sigma-deg", "mocap_sigma_yaw_deg", 1.0),
                 ("--slip", "slip_sigma", 1.0), ("--encoder-rate", "encoder_rate_hz", 1.0),
                 ("--mocap-rate", "mocap_rate_hz", 1.0), ("--gyro-noise", "gyro_sigma_radps", 1.0),
                 ("--gyro-rate", "gyro_rate_hz", 1.0))


def _positive(value: float | None, flag: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(f"{flag} must be positive, got {value:g}")


def _gyro_flags(args: argparse.Namespace) -> tuple[float | None, float]:
    """Gyro noise (None without ``--gyro``) and rate from the flags, checked."""
    noise, rate = getattr(args, "gyro_noise", None), getattr(args, "gyro_rate", None)
    if not getattr(args, "gyro", False):
        given = [f for f, v in (("--gyro-noise", noise), ("--gyro-rate", rate)) if v is not None]
        if given:
            raise InputError(f"{given[0]} is a setting of the gyro: give it with --gyro")
        return None, default_gyro_rate_hz()
    if args.reference != "fixes":
        raise InputError("--gyro is used between pose fixes (--reference fixes): motion "
                         "capture measures the heading already")
    _positive(noise, "--gyro-noise")
    _positive(rate, "--gyro-rate")
    return (estimation_defaults()["gyro_noise"] if noise is None else float(noise),
            default_gyro_rate_hz() if rate is None else float(rate))


def make_plan(args: argparse.Namespace, log: Callable[[str], None] = lambda m: None
              ) -> tuple[Plan, dict[str, float] | None, float | None]:
    """The plan ``args`` ask for, with the target and the time needed (both None without one).

    Raises
    ------
    InputError
        On bad arguments, or a plan too large to compute (exit code 2).
    EstimateUnreliable
        If the plan cannot determine the calibration, or the target needs more than
        ``--max-duration`` (exit code 1).
    """
    from sim.plan import (  # the planner loads when the command runs
        DEFAULT_EXTENT_M,
        MAX_EVALS,
        MAX_RUNS,
        PlanNoise,
        check_plan_size,
        check_range,
        check_reference,
        parse_target,
        plan_fixes,
        plan_for_target,
        plan_mocap,
        robot_limits,
    )

    check_reference(args.reference)
    for value, flag in ((args.duration, "--duration"), (args.max_extent, "--max-extent"),
                        (args.max_duration, "--max-duration")):
        _positive(value, flag)
    if args.seed < 0:
        raise InputError(f"--seed must be >= 0, got {args.seed}")
    if args.evals < 1:
        raise InputError(f"--evals must be >= 1, got {args.evals}")
    check_count(args.evals, MAX_EVALS, "--evals")
    check_count(args.runs, MAX_RUNS, "--runs")
    for flag, key, scale in _RANGED_FLAGS:
        value = getattr(args, flag.lstrip("-").replace("-", "_"))
        if value is not None and math.isfinite(value) and value > 0:  # else "must be positive"
            check_range(key, value / scale, flag, scale)
    gyro_sigma, gyro_rate = _gyro_flags(args)
    target = parse_target(args.target_std) if args.target_std is not None else None
    robot = load_robot(args.robot)
    extent = args.max_extent if args.max_extent is not None else DEFAULT_EXTENT_M[args.reference]
    limits = robot_limits(robot, args.max_wheel_speed, args.max_accel, extent)
    noise = PlanNoise(slip_sigma=args.slip, mocap_sigma_pos_m=args.mocap_sigma_mm / 1e3,
                      mocap_sigma_yaw_deg=args.mocap_sigma_deg,
                      fix_sigma_pos_m=args.fix_sigma_mm / 1e3,
                      fix_sigma_yaw_deg=args.fix_sigma_deg, encoder_rate_hz=args.encoder_rate,
                      mocap_rate_hz=args.mocap_rate, gyro_sigma_radps=gyro_sigma,
                      gyro_rate_hz=gyro_rate, wheel_walk=args.wheel_walk)
    rng = np.random.default_rng(args.seed)
    duration = args.duration if args.duration is not None else DEFAULT_DURATION_S
    check_plan_size(args.reference, duration, noise, n_runs=args.runs, max_evals=args.evals,
                    max_duration_s=args.max_duration if target is not None else None)
    log(f"plan: {args.reference} plan for {robot.name}: wheel speed <= "
        f"{limits.max_wheel_speed_radps:.2f} rad/s, acceleration <= "
        f"{limits.max_accel_mps2:.3f} m/s^2, extent <= {limits.max_extent_m:g} m "
        f"({limits.source})")
    if args.reference == "mocap":
        plan = plan_mocap(robot, duration, limits, noise, rng, max_evals=args.evals, log=log)
    else:
        plan = plan_fixes(robot, args.runs, duration, limits, noise, rng, max_evals=args.evals,
                          log=log)
    if target is None:
        return plan, None, None
    plan, needed = plan_for_target(plan, target, args.max_duration, log)
    return plan, target, needed


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """The human-readable summary ``omnical plan`` prints on stdout."""
    lines = [f"{summary['reference']} plan for {summary['robot']}: {len(summary['runs'])} "
             f"run(s), {summary['duration_s']:.1f} s of motion"]
    ratio = summary.get("baseline", {}).get("ratio", {})
    base = summary.get("baseline", {}).get("name", "")
    gyro = summary.get("gyro", {})
    gyro_ratio = gyro.get("ratio", {})
    same_ratio = gyro.get("same_runs_without", {}).get("ratio", {})
    if gyro:
        lines.append(f"  with a yaw-rate gyro: {gyro['sigma_radps']:g} rad/s per sample at "
                     f"{gyro['rate_hz']:g} Hz (its scale error, delay and a bias per run estimated "
                     "too); ratios: to the plan made without the gyro, and to these runs "
                     "without it")
    for key, std in summary["predicted_std"].items():
        name = key.rsplit("_", 1)[0]
        extra = f"  ({ratio[name]:.2f} x {base})" if name in ratio else ""
        gyro_parts = []
        if name in gyro_ratio:
            gyro_parts.append(f"{gyro_ratio[name]:.2f} x the plan without the gyro")
        if name in same_ratio:
            gyro_parts.append(f"{same_ratio[name]:.2f} x these runs without it")
        if gyro_parts:
            extra += f"  ({'; '.join(gyro_parts)})"
        lines.append(f"  predicted std {key:<12} {std:.3g}{extra}")
    if ratio:
        pk = summary["baseline"]["peaks"]
        lines.append(f"  ({base} at the same duration peaks at {pk['wheel_speed_radps']:.1f} "
                     f"rad/s and {pk['accel_mps2']:.2f} m/s^2; this plan may use "
                     f"{summary['limits']['max_wheel_speed_radps']:.1f} rad/s and "
                     f"{summary['limits']['max_accel_mps2']:.2f} m/s^2)")
    if summary.get("target_std") is not None:
        lines.append(f"time needed for the target {summary['target_std']}: "
                     f"{summary['time_needed_s']:.0f} s")
    return lines


def run(args: argparse.Namespace) -> int:
    """Run ``omnical plan`` from parsed arguments; returns the exit code."""
    from sim.plan_report import write_plan

    progress = Progress(args.quiet)
    out = Path(args.output)
    with guarded_outputs(command_inputs((), (args.robot,))) as outputs:
        folder = outputs.folder(out)  # checks the output path before the planning starts
        plan, target, needed = make_plan(args, progress.log)
        summary = write_plan(plan, folder, target, needed)
    summary["folder"] = str(out)
    progress.log(f"plan: wrote {len(summary['files'])} files into {out}")
    if args.json:
        emit_json(summary)
    else:
        print("\n".join(summary_lines(summary)))
    return 0

