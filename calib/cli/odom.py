"""``omnical odom LOG --robot CALIB.yaml -o ODOM.mcap``: the odometry EKF over a logged run.

Runs the streaming odometry filter (:func:`calib.odometry.run_odometry`, the filterpy path) over
every run of the log with the calibrated robot and writes ``nav_msgs/msg/Odometry`` on ``/odom``
(``odom`` -> ``base_link``) at every encoder sample, with the full 6x6 pose and twist
covariances; ``--tum`` also writes the track as a TUM file, which evo reads.

The calibration's parameter covariance enters the odometry covariance through the Schmidt
consider treatment (``--no-consider`` takes the robot as exact). The wheel slip level comes from
``--slip``, else the calibration's ``noise.slip``, else the documented default of
:class:`calib.odometry.OdometryConfig` (with a warning). The gyro of the log (``/imu``, or
``--imu-topic``, which must then be in the log) is fused when the log has one, unless
``--no-gyro``.

A log with several runs (an OptiOdom session) needs ``-o DIR`` (and ``--tum DIR``): one
``DIR/<run>.mcap`` (``<run>.tum``) per run; an ``-o`` ending in ``.mcap`` then is refused. An
``-o`` that does not end in ``.mcap`` is always a folder. All outputs are written or none.

A summary per run (distance, slip events, dropped messages, final pose and its covariance) goes
to stderr, or with ``--json`` a JSON document to stdout.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from calib._files import safe_component
from calib.cli.common import (
    add_read_options,
    command_inputs,
    emit_json,
    guarded_outputs,
    log_read_options,
    noise_level,
)
from calib.errors import InputError
from calib.robot import NOISE_MAX, Calibration, Robot, load_robot
from calib.runlog import RunLog

if TYPE_CHECKING:
    from calib.odometry import OdometryConfig, OdometryRun, OdometryTrack
    from calib.odometry.noise import NoiseChoice

#: Suffix of an odometry MCAP file; an ``-o`` without it is a folder.
MCAP_SUFFIX = ".mcap"

#: Smallest eigenvalue of a published 3x3 covariance (m^2, m rad, rad^2; twist per s^2): a
#: standard deviation of 10 um (10 urad). The odom frame starts exactly at the first encoder
#: sample, so the filter's pose covariance starts at zero and stays rank-deficient, with rounding
#: below zero, for the first intervals; robot_localization clamps such a matrix and fuse drops
#: the message. The floor changes nothing once the covariance has grown.
COVARIANCE_FLOOR = 1e-10


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``odom`` subcommand."""
    p = sub.add_parser("odom", help="run the odometry EKF with a calibration over a log",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("logs", nargs=1, metavar="LOG",
                   help="log: .mcap, rosbag2 folder, CSV folder, OptiOdom session or run file")
    add_read_options(p)
    p.add_argument("-o", "--output", required=True, metavar="ODOM.mcap",
                   help="odometry MCAP to write (a folder, one <run>.mcap per run, for a log "
                        "with several runs)")
    p.add_argument("--tum", metavar="FILE",
                   help="also write the track as a TUM file (a folder for several runs)")
    p.add_argument("--slip", type=noise_level("--slip", "slip"), default=None,
                   help=f"relative white wheel slip per 1 ms (std, 0 to {NOISE_MAX['slip']:g}, "
                        "as the calibration file's noise.slip); default the calibration's "
                        "noise.slip, else the filter's default")
    p.add_argument("--wheel-walk", type=noise_level("--wheel-walk", "wheel_walk"), default=None,
                   metavar="RAD_PER_SQRT_S",
                   help="additive wheel-angle random walk (std per sqrt(s)); default the "
                        "calibration's noise.wheel_walk, else 0")
    p.add_argument("--no-consider", action="store_true",
                   help="take the calibrated robot as exact (ignore its covariance)")
    p.add_argument("--no-gyro", action="store_true", help="encoders only, even with a gyro")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=run)


# ---------------------------------------------------------------------- configuration
def load_calibration(spec: str) -> Calibration:
    """The calibration of ``--robot``: a calibration or robot file, or a preset name.

    A robot file or a preset reads as a calibration without covariance and without noise.

    Raises
    ------
    RobotFileError
        A missing or invalid file.
    """
    if not os.path.exists(spec):
        return Calibration(load_robot(spec))
    return Calibration.from_yaml(spec)


def odometry_config(calibration: Calibration, noise: NoiseChoice, *, gyro: bool,
                    consider: bool) -> OdometryConfig:
    """The filter's configuration for a calibration (consider parameters from its covariance).

    Raises
    ------
    InputError
        A covariance that lacks a parameter of the model or is not positive semi-definite.
    """
    from calib.odometry import GyroNoise, OdometryConfig

    return OdometryConfig.from_calibration(calibration, consider=consider,
                                           slip_sigma=noise.slip_sigma,
                                           wheel_walk=noise.wheel_walk,
                                           gyro=GyroNoise() if gyro else None)


def floored_covariance(cov: np.ndarray, floor: float = COVARIANCE_FLOOR) -> np.ndarray:
    """Symmetric covariances with every eigenvalue raised to at least ``floor``.

    Parameters
    ----------
    cov : ndarray, shape (N, 3, 3)
    floor : float

    Returns
    -------
    ndarray, shape (N, 3, 3)
        Positive definite: ``V max(w, floor) V^T`` of the symmetric part's ``V w V^T``.
    """
    c = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    w, v = np.linalg.eigh(c)
    if np.all(w >= floor):
        return c
    w = np.maximum(w, floor)
    out: np.ndarray = np.einsum("nij,nj,nkj->nik", v, w, v)
    return 0.5 * (out + np.swapaxes(out, 1, 2))


def publishable(track: OdometryTrack) -> OdometryTrack:
    """The track with :func:`floored_covariance` pose and twist covariances."""
    from calib.odometry import OdometryTrack

    return OdometryTrack(track.t, track.pose, track.twist, floored_covariance(track.pose_cov),
                         floored_covariance(track.twist_cov), topic=track.topic,
                         frame_id=track.frame_id, child_frame_id=track.child_frame_id)


# ---------------------------------------------------------------------- summary
def run_summary(run: RunLog, result: OdometryRun, track: OdometryTrack) -> dict[str, Any]:
    """The figures of one filtered run (for the stderr summary and ``--json``).

    Returns
    -------
    dict
        ``name``, ``samples``, ``duration_s``, ``distance_m``, ``slip_events`` (list of
        mappings), ``gated_samples``, ``dropped`` (by reason and ``total``), ``gaps``,
        ``final_pose`` (x m, y m, theta rad), ``final_pose_cov`` and ``final_twist_cov``
        (3x3 over x, y, yaw), ``final_pose_cov_6x6`` (ROS layout, 36 values) and
        ``final_pose_std`` (m, m, deg), all of ``track`` (the published one).
    """
    from calib.odometry import covariance_6x6

    tr, s = track, result.summary
    pcov = tr.pose_cov[-1]
    return {
        "name": run.name,
        "samples": len(tr),
        "duration_s": float(tr.t[-1] - tr.t[0]),
        "distance_m": s.distance_m,
        "encoder_messages": s.encoder,
        "gyro_messages": s.gyro,
        "slip_events": [{"wheel": e.wheel_name, "t_start_s": e.t_start_s, "t_end_s": e.t_end_s,
                         "samples": e.samples, "max_d2": e.max_d2} for e in s.slip_events],
        "gated_samples": s.gated_samples,
        "dropped": {"duplicate": s.dropped_duplicate, "out_of_order": s.dropped_out_of_order,
                    "late_gyro": s.dropped_late_gyro, "total": s.dropped},
        "gaps": s.gaps,
        "final_pose": tr.pose[-1].tolist(),
        "final_pose_cov": pcov.tolist(),
        "final_twist_cov": tr.twist_cov[-1].tolist(),
        "final_pose_cov_6x6": covariance_6x6(pcov).tolist(),
        "final_pose_std": [math.sqrt(max(pcov[0, 0], 0.0)), math.sqrt(max(pcov[1, 1], 0.0)),
                           math.degrees(math.sqrt(max(pcov[2, 2], 0.0)))],
    }


def _summary_lines(row: dict[str, Any]) -> list[str]:
    x, y, th = row["final_pose"]
    sx, sy, sth = row["final_pose_std"]
    d = row["dropped"]
    lines = [
        f"odom: {row['name']}: wrote {row['output']} ({row['samples']} odometry messages, "
        f"{row['duration_s']:.1f} s, distance {row['distance_m']:.3f} m)",
        f"  slip events {len(row['slip_events'])} ({row['gated_samples']} gated samples), "
        f"dropped messages {d['total']} (duplicate {d['duplicate']}, out of order "
        f"{d['out_of_order']}, late gyro {d['late_gyro']}), gaps {row['gaps']}",
        f"  final pose x {x:+.4f} m, y {y:+.4f} m, yaw {math.degrees(th):+.2f} deg; "
        f"sd x {sx:.4g} m, y {sy:.4g} m, yaw {sth:.4g} deg",
        "  final pose covariance (x, y, yaw; m^2, m rad, rad^2): "
        + "; ".join(" ".join(f"{v:+.3e}" for v in r) for r in row["final_pose_cov"]),
    ]
    lines += [f"  slip {e['wheel']} {e['t_start_s']:.3f}-{e['t_end_s']:.3f} s "
              f"({e['samples']} samples, max d2 {e['max_d2']:.1f})" for e in row["slip_events"]]
    return lines


# ---------------------------------------------------------------------- command
def _targets(runs: list[RunLog], output: Path, tum: Path | None, out_dir: Path,
             tum_dir: Path | None) -> list[tuple[Path, Path | None, Path, Path | None]]:
    """Per run: (staged odometry path, staged TUM path, shown odometry path, shown TUM path)."""
    names = [safe_component(r.name) for r in runs]
    if len(set(names)) != len(names):
        raise InputError(f"runs with the same name {names} would overwrite each other's "
                         "odometry files")
    out: list[tuple[Path, Path | None, Path, Path | None]] = []
    for name in names:
        staged_tum = None if tum_dir is None else tum_dir / f"{name}.tum"
        shown_tum = None if tum is None else tum / f"{name}.tum"
        out.append((out_dir / f"{name}{MCAP_SUFFIX}", staged_tum, output / f"{name}{MCAP_SUFFIX}",
                    shown_tum))
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``omnical odom``."""
    from calib.io import read_logs, write_odometry  # the readers and the filter load here
    from calib.odometry import config_summary, run_odometry
    from calib.odometry.noise import choose_noise

    if not args.robot:
        raise InputError("--robot is required: the calibration file of the robot")
    log = args.logs[0]
    output = Path(args.output)
    tum = Path(args.tum) if args.tum else None
    single = output.suffix == MCAP_SUFFIX
    if tum is not None and (tum.suffix == ".tum") != single:
        raise InputError(f"--tum {tum} must be a .tum file with -o ODOM.mcap, and a folder with "
                         "-o DIR")
    rows: list[dict[str, Any]] = []
    inputs = command_inputs([log], (args.robot, args.ground_truth))
    with guarded_outputs(inputs) as outputs:
        staged_out = outputs.file(output) if single else outputs.folder(output)
        staged_tum = None
        if tum is not None:
            staged_tum = outputs.file(tum) if single else outputs.folder(tum)
        calibration = load_calibration(args.robot)
        noise = choose_noise(calibration, args.slip, args.robot, args.wheel_walk)
        # The configuration is built (and the covariance checked) before the log is read.
        config = odometry_config(calibration, noise, gyro=False, consider=not args.no_consider)
        robot: Robot = calibration.robot
        # The filter runs on the encoders alone: a gap in the ground truth does not split
        # the run here (calibrate and evaluate split it).
        runs = read_logs([log], robot, split_gaps=False, **log_read_options(args))
        if single and len(runs) > 1:
            raise InputError(f"{log} has {len(runs)} runs; give -o DIR (and --tum DIR) for one "
                             f"<run>{MCAP_SUFFIX} per run")
        if single:
            targets = [(staged_out, staged_tum, output, tum)]
        else:
            targets = _targets(runs, output, tum, staged_out, staged_tum)
        if noise.warning is not None:
            sys.stderr.write(f"odom: warning: {noise.warning}\n")
        for r, (odo_path, tum_path, shown, shown_tum) in zip(runs, targets, strict=True):
            use_gyro = not args.no_gyro and r.gyro_t.size > 0
            cfg = odometry_config(calibration, noise, gyro=True,
                                  consider=not args.no_consider) if use_gyro else config
            result = run_odometry(r, cfg)
            tr = publishable(result.track)
            origin = int(r.meta.get("time_origin_ns", 0))
            write_odometry(odo_path, tr.t, tr.pose, tr.twist, tr.pose_cov, tr.twist_cov,
                           time_origin_ns=origin)
            if tum_path is not None:
                write_odometry(tum_path, tr.t, tr.pose, tr.twist, tr.pose_cov, tr.twist_cov,
                               time_origin_ns=origin)
            row = run_summary(r, result, tr)
            row.update(output=str(shown), tum=None if shown_tum is None else str(shown_tum),
                       gyro=use_gyro, config=dict(config_summary(cfg)))
            rows.append(row)
    doc = {"robot": args.robot, "log": log, "slip_source": noise.source,
           "slip_sigma": noise.slip_sigma, "wheel_walk": noise.wheel_walk,
           "consider": config.param_cov is not None,
           "runs": rows}
    if args.json:
        emit_json(doc)
    else:
        lines = [f"odom: {len(rows)} run{'s' if len(rows) != 1 else ''}, wheel slip "
                 f"{noise.slip_sigma:.3g} per 1 ms step and walk {noise.wheel_walk:.3g} "
                 f"rad/sqrt(s) ({noise.source}), consider "
                 f"{'on' if doc['consider'] else 'off'}"]
        for row in rows:
            lines += _summary_lines(row)
        sys.stderr.write("\n".join(lines) + "\n")
    return 0

