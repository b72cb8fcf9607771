"""``omnical power --robot R -o DIR [--json]``: the drives' power study (seed Fig. 6).

Evaluates the motor, gear and supply demands of every wheel over a grid of speed,
acceleration and direction of travel (:mod:`sim.power`) and writes into DIR:

- ``power.png``: worst-wheel mechanical power and load ratio over speed x acceleration (in the
  worst direction), the load ratio over direction x speed when cruising, and each
  limit's ratio over direction at the design point; inadmissible regions hatched, the design
  targets (10 km/h, 2 m/s^2) marked;
- ``power_grid.csv``: one row per grid point with the worst wheel's figures, the ratio to each
  limit and whether the point is admissible.

DIR is created, or merged into; both files are written or neither.

It prints whether the design targets are feasible and in which directions, with the worst-case
motor torque, speed and power at the design point and the margin to each limit (``--json``: the
same as JSON). Files are written whole or not at all. Exit 0 whatever the verdict; 2 on bad
input.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from calib._typing import Array
from calib.cli.common import (
    command_inputs,
    deferred_argument,
    emit_json,
    finite_float,
    guarded_outputs,
)
from calib.errors import InputError
from calib.robot import load_robot


def _power_target(name: str) -> float:
    """``sim.power.<name>``, loaded on first use (building the parser does not load sim.power)."""
    from sim import power

    return float(getattr(power, name))


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``power`` subcommand to the ``omnical`` parser."""
    p = subparsers.add_parser(
        "power", help="power study of the drives: can the robot reach its speed/acceleration?",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robot", required=True, metavar="R",
                   help="robot or calibration YAML, or a preset (omr4)")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="folder for power.png and power_grid.csv (created if missing)")
    p.add_argument("--json", action="store_true", help="print the verdict as JSON")
    p.add_argument("--speed-max", type=finite_float("--speed-max", 100), default=3.0, metavar="MPS",
                   help="largest speed of the grid, m/s (default 3)")
    p.add_argument("--accel-max", type=finite_float("--accel-max", 1e3), default=3.0,
                   metavar="MPS2", help="largest acceleration of the grid, m/s^2 (default 3)")
    p.add_argument("--speed-step", type=finite_float("--speed-step"), default=0.1, metavar="MPS",
                   help="speed step, m/s (default 0.1)")
    p.add_argument("--accel-step", type=finite_float("--accel-step"), default=0.1, metavar="MPS2",
                   help="acceleration step, m/s^2 (default 0.1)")
    p.add_argument("--direction-step", type=finite_float("--direction-step"), default=5.0,
                   metavar="DEG", help="direction step, deg (default 5)")
    deferred_argument(p, "--target-speed", type=finite_float("--target-speed", 100),
                      resolve=lambda: _power_target("TARGET_SPEED_MPS"), metavar="MPS",
                      help="design speed, m/s (default {default:.3g})")
    deferred_argument(p, "--target-accel", type=finite_float("--target-accel", 1e3),
                      resolve=lambda: _power_target("TARGET_ACCEL_MPS2"), metavar="MPS2",
                      help="design acceleration, m/s^2 (default {default:g})")
    p.set_defaults(func=run)


def _axis(top: float, step: float, what: str) -> Array:
    if not (math.isfinite(top) and math.isfinite(step) and top > 0 and 0 < step <= top):
        raise InputError(f"{what}: need a positive maximum and 0 < step <= maximum")
    ratio = top / step
    if not ratio < 2000:
        raise InputError(f"{what}: at most 2001 grid values, got {ratio + 1:.3g}")
    count = math.floor(ratio + 1e-9) + 1
    return np.round(np.arange(count) * step, 10)


def run(args: argparse.Namespace) -> int:
    """Run the study for ``args`` (see :func:`register`); return the exit code."""
    from sim.dynamic import DynamicParams  # the dynamics load when the command runs
    from sim.power import design_verdict, power_study
    from sim.power_report import format_summary, summarise, write_files

    robot = load_robot(args.robot)
    params = DynamicParams.omr4()
    speeds = _axis(args.speed_max, args.speed_step, "--speed-max/--speed-step")
    accels = _axis(args.accel_max, args.accel_step, "--accel-max/--accel-step")
    if not (math.isfinite(args.direction_step) and 360 / 2001 <= args.direction_step <= 90):
        raise InputError("--direction-step must be in [0.18, 90] deg (at most 2001 directions)")
    directions = np.arange(0.0, 360.0 - 1e-9, args.direction_step)
    for name, v in (("--target-speed", args.target_speed), ("--target-accel", args.target_accel)):
        if not (math.isfinite(v) and v >= 0):
            raise InputError(f"{name} must be a finite number >= 0")
    out = Path(args.output)
    with guarded_outputs(command_inputs((), (args.robot,))) as outputs:
        staged = outputs.folder(out)
        study = power_study(robot, params, speeds, accels, directions)
        verdict = design_verdict(robot, params, args.target_speed, args.target_accel)
        summary = summarise(robot, params, study, verdict)
        files = write_files(staged, study, verdict, robot.name)
    summary["files"] = {k: str(out / Path(v).relative_to(staged)) for k, v in files.items()}
    if args.json:
        emit_json(summary)
    else:
        sys.stdout.write(format_summary(summary))
    return 0
