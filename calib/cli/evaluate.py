"""``omnical evaluate LOG... --robot CALIB.yaml``: dead-reckoning errors, beside a baseline.

The calibration's ``mocap_extrinsic`` (its fitted marker offset) places the mocap body on the
dead-reckoned base, so the track compared with the ground truth is the marker's; the
``--baseline`` robot is taken with the body at its base.

With ``--tum DIR`` the ground truth and the dead-reckoned trajectories of every run are written
as ``DIR/<run>_<label>.tum``, all or none; a run name from the log is made one safe path
component first.
"""

from __future__ import annotations

import argparse
import os
import sys

from calib._files import safe_component
from calib.cli.common import (
    add_log_arguments,
    command_inputs,
    emit_json,
    guarded_outputs,
    load_logs,
    positive_int,
)
from calib.errors import InputError
from calib.evaluate import dead_reckon_run, summarise, track_errors
from calib.robot import PRESETS, Calibration, MocapExtrinsic, load_robot

_COLS = (("final_position_m", "final m"), ("max_position_m", "max m"),
         ("final_heading_deg", "head deg"), ("ape_rmse_m", "APE m"), ("rpe_rmse_m", "RPE m"))


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``evaluate`` subcommand."""
    p = sub.add_parser("evaluate", help="dead-reckoning errors of a robot file on logged runs",
                       description=__doc__)
    add_log_arguments(p)
    p.add_argument("--baseline", metavar="NOMINAL.yaml",
                   help="a second robot file to compare with (e.g. the nominal one)")
    p.add_argument("--rpe-delta", type=positive_int("--rpe-delta"), default=1,
                   help="RPE frame distance (default 1)")
    p.add_argument("--tum", metavar="DIR",
                   help="write ground truth and dead-reckoned trajectories as TUM files")
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    p.set_defaults(func=run)


def mocap_extrinsic(spec: str) -> MocapExtrinsic | None:
    """The ``mocap_extrinsic`` of the calibration file ``spec`` (None for a preset name).

    A robot file without one reads as the identity; the fitted marker offset of a calibration
    makes the dead-reckoned track the marker's, as the ground truth is.
    """
    if not os.path.exists(spec) and spec in PRESETS:
        return None
    return Calibration.from_yaml(spec).mocap_extrinsic


def run(args: argparse.Namespace) -> int:
    """Run ``omnical evaluate``."""
    # the log readers and writers load when the command runs
    from calib.io import write_tum
    from calib.io.api import require_ground_truth

    if not args.robot:
        raise InputError("--robot is required: the calibration (or robot) file to evaluate")
    inputs = command_inputs(args.logs, (args.robot, args.baseline, args.ground_truth))
    with guarded_outputs(inputs) as outputs:
        folder = outputs.folder(args.tum) if args.tum else None
        robot, runs = load_logs(args)
        require_ground_truth(runs)
        robots = {"calibrated": robot}
        extrinsics = {"calibrated": mocap_extrinsic(args.robot)}
        if args.baseline:
            robots["baseline"] = load_robot(args.baseline)
            extrinsics["baseline"] = None
        tracks = {label: [dead_reckon_run(r, rob, extrinsics[label]) for r in runs]
                  for label, rob in robots.items()}
        report: dict = {}
        for label, tr in tracks.items():
            errs = [track_errors(r.name, *x, rpe_delta=args.rpe_delta)
                    for r, x in zip(runs, tr, strict=True)]
            report[label] = {"summary": summarise(errs), "runs": [e.as_dict() for e in errs]}
        if folder is not None:
            names = [safe_component(r.name) for r in runs]
            if len(set(names)) != len(names):
                raise InputError(f"runs with the same name {names} would overwrite each "
                                 "other's TUM files")
            for k, name in enumerate(names):
                for label, tr in tracks.items():
                    t, est, truth = tr[k]
                    write_tum(folder / f"{name}_{label}.tum", t, est)
                write_tum(folder / f"{name}_ground_truth.tum", t, truth)
    if args.json:
        emit_json(report)
        return 0
    out = sys.stdout
    header = f"{'run':<24}" + "".join(f"{h:>11}" for _, h in _COLS)
    for label, block in report.items():
        out.write(f"\n{label} ({robots[label].name})\n{header}\n")
        for row in block["runs"]:
            out.write(f"{row['name']:<24}" + "".join(f"{row[k]:>11.4f}" for k, _ in _COLS)
                      + "\n")
        s = block["summary"]
        out.write(f"{'mean final / max final / mean heading':<40} "
                  f"{s['mean_final_position_m']:.4f} m / {s['max_final_position_m']:.4f} m / "
                  f"{s['mean_final_heading_deg']:.2f} deg\n")
        out.write(f"{'mean max position error / mean APE':<40} "
                  f"{s['mean_max_position_m']:.4f} m / {s['mean_ape_rmse_m']:.4f} m\n")
    return 0
