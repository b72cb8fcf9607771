"""``omnical robot init -o R.yaml [--from LOG...] [--preset NAME]`` and ``omnical robot show``.

``robot init`` writes a robot file with every field explained in comments
(:func:`calib.robot_init.robot_file_text`): without ``--from`` a template (the preset's values
with ``--preset``, else the seed robot's); with ``--from`` the wheels of logs with ground truth
(:func:`calib.robot_init.fit_wheels`: each wheel's drive direction, encoder sign, radius and
arm; the tick resolution the logs record, else ``--ticks-per-rev`` or the preset's). With both,
the fit is also compared with the preset and every wheel that differs is named. The output is
never one of the logs and is written whole or not at all.

``robot show PRESET`` prints a preset as that file. The fitting lives in
:mod:`calib.robot_init`; this module parses and prints.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from calib.cli.common import (
    Progress,
    add_read_options,
    command_inputs,
    emit_json,
    guarded_outputs,
    log_read_options,
    positive_float,
)
from calib.errors import InputError
from calib.robot import PRESETS, TICKS_PER_REV_RANGE, Robot, Topics
from calib.robot_init import (
    WheelFits,
    fit_wheels,
    robot_file_text,
    robot_from_fits,
    template_text,
    wheel_fixes,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``robot`` subcommand with ``init`` and ``show``."""
    p = subparsers.add_parser(
        "robot",
        help="write a robot file: a commented template, or one fitted from logs",
        description="Robot files (omnical-robot/1): 'init' writes one with every field "
        "explained in comments, from a preset or fitted from logs with ground truth; 'show' "
        "prints a preset as that file.",
    )
    sub = p.add_subparsers(dest="robot_command", metavar="ACTION", parser_class=type(p))
    init = sub.add_parser(
        "init",
        help="write a commented robot file (template, preset, or fitted from logs)",
        description="Write a robot file with every field explained in comments. Without "
        "--from: a template (the --preset's values, else the seed robot's, to be replaced). "
        "With --from: each wheel's drive direction (beta_deg), encoder sign, radius and arm "
        "fitted from logs with ground truth, and the tick resolution the logs record (else "
        "--ticks-per-rev or the --preset's); with --preset too, every wheel that differs from "
        "the preset is named.",
    )
    init.add_argument("-o", "--output", required=True, metavar="R.yaml",
                      help="robot file to write (never one of the logs)")
    init.add_argument("--from", dest="logs", nargs="+", metavar="LOG",
                      help="logs with ground truth (.mcap, rosbag2 folder, CSV folder, "
                           "OptiOdom session or run file) to fit the wheels from")
    init.add_argument("--preset", choices=PRESETS,
                      help="start from this preset (name, topics, tick resolution)")
    init.add_argument("--name", help="robot name (default: the preset's, else the file's stem)")
    init.add_argument("--ticks-per-rev", type=positive_float(
        "--ticks-per-rev", TICKS_PER_REV_RANGE[1], TICKS_PER_REV_RANGE[0]), metavar="N",
        help="ticks per wheel revolution, for logs that do not record it")
    add_read_options(init, robot=False)
    init.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    init.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    init.set_defaults(func=run_init)
    show = sub.add_parser("show", help="print a preset as a robot file",
                          description="Print a preset as a commented robot file (YAML).")
    show.add_argument("preset", choices=PRESETS, metavar="PRESET",
                      help=f"preset name: {', '.join(PRESETS)}")
    show.set_defaults(func=run_show)
    p.set_defaults(func=lambda args: _no_action(p))


def _no_action(p: argparse.ArgumentParser) -> int:
    p.print_help(sys.stderr)
    return 2


def run_show(args: argparse.Namespace) -> int:
    """``omnical robot show PRESET``."""
    sys.stdout.write(robot_file_text(Robot.preset(args.preset)))
    return 0


def _fit_summary(fits: WheelFits) -> list[dict[str, Any]]:
    return [{"name": w.name, "direction_deg": w.direction_deg, "encoder_sign": w.encoder_sign,
             "radius_m": w.radius_m, "arm_m": w.arm_m, "explained": w.explained,
             "sign_t": w.sign_t, "direction_se_deg": w.direction_se_deg}
            for w in fits.wheels]


def _fit_table(fits: WheelFits, robot: Robot) -> str:
    rows = [f"{'wheel':<12} {'fitted_deg':>10} {'beta_deg':>8} {'sign':>4} {'radius_m':>9} "
            f"{'arm_m':>7} {'explained':>9}"]
    for w, r in zip(fits.wheels, robot.wheels, strict=True):
        rows.append(f"{w.name:<12} {w.direction_deg:>10.1f} {r.beta_deg:>8g} "
                    f"{w.encoder_sign:>+4d} {w.radius_m:>9.4f} {w.arm_m:>7.4f} "
                    f"{w.explained:>9.2%}")
    return "\n".join(rows)


def run_init(args: argparse.Namespace) -> int:
    """``omnical robot init``."""
    progress = Progress(args.quiet or args.json)
    preset = Robot.preset(args.preset) if args.preset else None
    name = args.name or (preset.name if preset else Path(args.output).stem)
    if not name.strip():
        raise InputError("--name must not be empty")
    if not args.logs:
        for flag, value in (("--ticks-per-rev", args.ticks_per_rev),
                            ("--ground-truth", args.ground_truth),
                            ("--counter-bits", args.counter_bits)):
            if value is not None:
                raise InputError(f"{flag} applies to --from LOG only")
    with guarded_outputs(command_inputs(args.logs or ())) as out:
        staged = out.file(args.output)
        summary: dict[str, Any] = {"output": str(args.output)}
        read = log_read_options(args)
        topics = vars(preset.topics) if preset is not None else {}
        topics = {**topics, **(read["topics"] or {})}
        if not args.logs:
            text = (robot_file_text(replace(preset.with_name(name), topics=Topics(**topics)))
                    if preset is not None else template_text(name, Topics(**topics)))
        else:
            from calib.io import read_logs  # the log readers load only for --from

            runs = read_logs(args.logs, None, topics=read["topics"],
                             counter_bits=read["counter_bits"],
                             ground_truth=read["ground_truth"])
            fallback = args.ticks_per_rev or (preset.ticks_per_rev if preset else None)
            fits = fit_wheels(runs, fallback)
            fitted = robot_from_fits(fits, name, Topics(**topics))
            notes = [f"Fitted by omnical robot init from {len(runs)} run(s) of "
                     f"{', '.join(str(p) for p in args.logs)} ({fits.steps} steps):",
                     *(f"  {w.name}: drive direction {w.direction_deg:.2f} deg, sign "
                       f"{w.encoder_sign:+d}, radius {w.radius_m:.4f} m, arm {w.arm_m:.4f} m"
                       for w in fits.wheels),
                     "beta_deg is that direction rounded; radius_m and arm_m the means."]
            text = robot_file_text(fitted, notes)
            summary.update(robot=fitted.to_dict(), runs=len(runs), steps=fits.steps,
                           fit=_fit_summary(fits))
            if not args.json:
                sys.stdout.write(_fit_table(fits, fitted) + "\n")
            if preset is not None:
                fixes = wheel_fixes(preset, runs)
                summary["preset_fixes"] = fixes or []
                progress.log(f"the logs match preset {preset.name!r}" if not fixes else
                             f"the logs differ from preset {preset.name!r}: {'; '.join(fixes)}")
        staged.write_text(text, encoding="utf-8")
    progress.log(f"wrote {args.output}")
    if args.json:
        emit_json(summary)
    return 0
