"""``omnical calibrate LOG...``: fit skews, radius and arm with their uncertainty.

The calibration file (``-o``) and the report folder (``--report``) are checked before the logs
are read and written together at the end: both or neither, never over an input.

Without ``--slip`` / ``--mocap-sigma-*`` the noise levels are estimated from the data (variance
components, :mod:`calib.estimate.variance`) into the file's ``noise`` section (``estimated:
true``); any of those flags fixes the levels as given (``estimated: false``).

Without ``--model`` the model is chosen from the data: the per-wheel fit first, a Wald test on
its radius differences (with the marker offset; without it also on the arm differences), and the
shared fit from there unless the test says the wheels differ. The marker offset is estimated by
default when the ground truth is mocap, with the shared model (the per-wheel model's arms absorb
it), never with pose fixes (``--fixes``, ``--reference fixes``: :mod:`calib.cli.fixes`). The
choice, the statistic and a misfit warning are in the file's ``fit`` section and on stderr.
The report (``--report``) opens its plots with the noise study (:mod:`calib.noise_plots`): the
fitted wheels' residuals against the noise section's model (not drawn for pose fixes).
Without ``--estimator`` the back end is ``graph``, or ``windowed`` when the graph fit's errors
are correlated in time far beyond its white-noise model (as on real robots; the
``fit.estimator_selection`` record says which and why).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from calib.cli.common import (
    Progress,
    add_estimation_arguments,
    add_log_arguments,
    command_inputs,
    emit_json,
    estimation_options,
    guarded_outputs,
    is_default,
    load_logs,
    marker_default,
)
from calib.cli.fixes import add_fix_arguments, fix_ground_truth
from calib.errors import EstimateUnreliable
from calib.report import write_report  # light: the plotting back end loads when it draws

#: The flags that fix the noise levels instead of estimating them.
NOISE_FLAGS = ("slip", "mocap_sigma_mm", "mocap_sigma_deg", "wheel_walk")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``calibrate`` subcommand."""
    p = sub.add_parser("calibrate", help="estimate skews, radius and arm from logged runs",
                       description=__doc__)
    add_log_arguments(p)
    add_estimation_arguments(p)
    add_fix_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="CALIB.yaml",
                   help="calibration file to write")
    p.add_argument("--report", metavar="DIR", help="write plots and tables into DIR")
    p.add_argument("--json", action="store_true", help="print the calibration as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``omnical calibrate``."""
    # the estimators, the log readers and the noise study load when a command needs them
    from calib.estimate import calibrate
    from calib.io.api import require_ground_truth
    from calib.noise_plots import FIXES_NOTE, calibration_noise_study
    from calib.recording import recording_advice
    from calib.report import clock_offset_lines

    options = estimation_options(args)
    given = any(not is_default(getattr(args, n)) for n in NOISE_FLAGS)
    options = replace(options, estimate_noise=not given)
    progress = Progress(quiet=args.quiet)
    inputs = command_inputs(args.logs, (args.robot, args.ground_truth, args.fixes))
    with guarded_outputs(inputs) as out:
        cal_path = out.file(args.output)
        report = out.folder(args.report) if args.report else None
        robot, runs = load_logs(args)
        progress.log(f"calibrate: read {len(runs)} runs")
        runs, options = fix_ground_truth(args, runs, options, progress.log)
        require_ground_truth(runs)
        options = replace(options, marker_offset=marker_default(args, runs))
        result = calibrate(runs, robot, options, args.estimator, progress.log)
        if not result.reliable:
            ident = result.identifiability
            why = result.messages or ["the fit is unreliable"]
            # the advice before the further reasons: a long message is cut at its end
            raise EstimateUnreliable("; ".join(
                [f"the logs cannot determine the calibration: {why[0]}",
                 recording_advice(ident.names, ident.std_natural), *why[1:]]))
        result.calibration.write(cal_path)
        if report is not None:
            study = calibration_noise_study(result)
            written = write_report(report, runs, robot, result.calibration.robot,
                                   result.calibration.to_dict(), result.identifiability.table(),
                                   noise_study=FIXES_NOTE if study is None else study)
    progress.log(f"calibrate: wrote {args.output}")
    if args.report:
        progress.log(f"calibrate: report in {args.report} ({len(written)} files)")
    if args.json:
        emit_json(result.calibration.to_dict())
    else:
        c = result.calibration
        for w, s in zip(c.robot.wheels, c.std or (), strict=False):
            sys.stdout.write(
                f"{w.name}: skew {w.skew_deg:+.4f} +- {s['skew_deg']:.4f} deg, "
                f"r {w.radius_m * 1e3:.4f} +- {s['radius_m'] * 1e3:.4f} mm, "
                f"L {w.arm_m * 1e3:.3f} +- {s['arm_m'] * 1e3:.3f} mm\n")
        for line in clock_offset_lines(c.fit, c.covariance_order, c.covariance):
            sys.stdout.write(line + "\n")
    return 0
