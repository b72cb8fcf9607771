"""``omnical export CALIB.yaml --to omni-wheel-drive-controller -o PARAMS.yaml [--logs LOG...]``.

Writes the ROS 2 parameter file of ros2_controllers' ``omni_wheel_drive_controller`` fitted to a
calibration (see :mod:`calib.export` for the mapping, the fit and the covariances) and reports
what the controller's model cannot express: the joints the robot description must reverse, the
skews, radii and arms it drops, and the leftover dead-reckoning difference from the full
calibration on the calibration logs (``--logs``) or on a reference motion. A summary on stderr,
or with ``--json`` a JSON document on stdout.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calib._files import atomic_write, display_path
from calib.cli.common import (
    command_inputs,
    deferred_argument,
    emit_json,
    finite_float,
    guarded_outputs,
    positive_float,
)
from calib.robot import Calibration

if TYPE_CHECKING:
    from calib.export import ControllerFit, ExportOptions


def _export_value(name: str) -> Any:
    """``calib.export.<name>`` (the exporter, with scipy, loads on first use only)."""
    from calib import export

    value = getattr(export, name)
    return ", ".join(value) if name == "TARGETS" else value


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``export`` subcommand."""
    p = sub.add_parser(
        "export", help="export a calibration to a ROS 2 controller's parameter file",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("calibration", metavar="CALIB.yaml", help="calibration (or robot) file")
    deferred_argument(p, "--to", required=True, metavar="TARGET", is_default=False,
                      resolve=lambda: _export_value("TARGETS"), help="export target: {default}")
    p.add_argument("-o", "--output", required=True, metavar="PARAMS.yaml",
                   help="ROS 2 parameter file to write")
    p.add_argument("--logs", nargs="+", metavar="LOG",
                   help="the calibration logs: fit and leftover on them (default: a reference "
                        "motion)")
    deferred_argument(p, "--controller-name",
                      resolve=lambda: _export_value("DEFAULT_CONTROLLER_NAME"),
                      help="the controller's node name, a ROS 2 node name, optionally namespaced "
                           "(/robot1/NAME, or /**/NAME for any namespace; written as that key); "
                           "default {default}")
    p.add_argument("--rate-hz", type=positive_float("--rate-hz", 1e5, at_least=0.1), default=100.0,
                   help="the controller manager's update rate (Hz), default 100")
    p.add_argument("--horizon-s", type=positive_float("--horizon-s", 1e5), default=10.0,
                   help="horizon of the pose covariance (s), default 10")
    p.add_argument("--reference-speed", type=finite_float("--reference-speed", 100), default=0.5,
                   metavar="M_S",
                   help="speed of the reference motion without --logs (m/s), default 0.5")
    p.add_argument("--reference-yaw-rate", type=finite_float("--reference-yaw-rate", 1e3),
                   default=1.0, metavar="RAD_S",
                   help="yaw rate of the reference motion without --logs (rad/s), default 1")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=run)


def _summary(fit: ControllerFit, out: Path, options: ExportOptions) -> str:
    from calib.export import CONTROLLER_TYPE

    p = fit.params
    node = options.node
    lines = [
        f"export: wrote {out} (omni_wheel_drive_controller)",
        f"  node {node.key}, type {CONTROLLER_TYPE}: {node.load_hint()}",
        f"  update_rate assumed: {options.rate_hz:g} Hz (--rate-hz; the fit and the covariances "
        "are for that period)",
        f"  wheel_names {list(p.wheel_names)}, wheel_offset {p.wheel_offset_rad:+.6f} rad "
        f"({math.degrees(p.wheel_offset_rad):+.3f} deg)",
        f"  robot_radius {p.robot_radius_m * 1e3:.3f} mm, wheel_radius "
        f"{p.wheel_radius_m * 1e3:.4f} mm",
        "  reverse these joints (URDF axis and hardware interface sign): "
        + (", ".join(fit.reversed_joints) or "none"),
    ]
    n_motion = len(fit.leftover)
    where = (f"{n_motion} logged run{'s' if n_motion != 1 else ''}"
             if fit.motion_source == "logs" else f"a reference motion ({n_motion} pieces)")
    lines.append(f"  fit on {where}: RMS velocity error {fit.rms_velocity_error_m_s * 1e3:.3f} "
                 f"mm/s of {fit.rms_speed_m_s * 1e3:.1f} mm/s")
    lines.append("  dropped by the controller's model (per wheel):")
    for d in fit.dropped:
        lines.append(f"    {d['name']}: skew {d['skew_deg']:+.3f} deg, drive direction off by "
                     f"{d['direction_residual_deg']:+.3f} deg, radius "
                     f"{d['radius_residual_mm']:+.4f} mm, arm {d['arm_residual_mm']:+.3f} mm")
    s = fit.leftover_summary
    lines.append(
        f"  leftover (controller vs calibration dead reckoning): final position mean "
        f"{s['mean_final_position_m']:.4f} m, max {s['max_final_position_m']:.4f} m "
        f"({100 * s['mean_final_position_per_path']:.2f} % of path); mean position "
        f"{s['mean_mean_position_m']:.4f} m; final heading mean {s['mean_final_heading_deg']:.3f}"
        f" deg, max {s['max_final_heading_deg']:.3f} deg")
    c = fit.covariance_parts
    lines.append(
        f"  covariance ({c['parameter_source']}, {c['rate_hz']:g} Hz, pose after "
        f"{c['horizon_s']:g} s): pose sd x/y {math.sqrt(p.pose_variance[0]):.4g} m, yaw "
        f"{math.degrees(math.sqrt(p.pose_variance[5])):.4g} deg; twist sd vx "
        f"{math.sqrt(p.twist_variance[0]):.4g} m/s, vy {math.sqrt(p.twist_variance[1]):.4g} m/s,"
        f" omega {math.sqrt(p.twist_variance[5]):.4g} rad/s")
    lines += [f"  warning: {w}" for w in fit.warnings]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    """Run ``omnical export``."""
    # the exporter (with scipy) and the log readers load when the command runs
    from calib.export import ExportOptions, check_exportable, export, parameter_file
    from calib.io import read_logs

    src = Path(args.calibration)
    out = Path(args.output)
    with guarded_outputs(command_inputs(args.logs or (), (src,))) as outputs:
        staged = outputs.file(out)
        calibration = Calibration.from_yaml(src)
        check_exportable(calibration, args.to)
        options = ExportOptions(
            controller_name=args.controller_name, rate_hz=args.rate_hz,
            horizon_s=args.horizon_s,
            wheel_walk=float(calibration.noise.wheel_walk or 0.0)
            if calibration.noise is not None else 0.0,
            slip=calibration.noise.slip if calibration.noise is not None else None,
            reference_speed_m_s=args.reference_speed,
            reference_yaw_rate_rad_s=args.reference_yaw_rate)
        runs = read_logs(args.logs, calibration.robot) if args.logs else []
        fit = export(calibration, args.to, runs, options)
        text = parameter_file(fit, options.controller_name, source=display_path(src),
                              robot_name=calibration.robot.name)
        with atomic_write(staged) as fh:
            fh.write(text)
    if args.json:
        doc: dict[str, Any] = {"output": str(out), "node_key": options.node.key,
                               "update_rate_hz": options.rate_hz,
                               **fit.as_dict(options.controller_name)}
        emit_json(doc)
        for w in fit.warnings:
            sys.stderr.write(f"export: warning: {w}\n")
    else:
        sys.stderr.write(_summary(fit, out, options))
    return 0
