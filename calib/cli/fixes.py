"""Pose fixes on the command line: ``omnical calibrate --fixes FIXES.csv`` or ``--reference fixes``.

The flags, parsed here, of what :mod:`calib.pose_fixes` does (the policy lives there, for Python
users too):

- ``--fixes FIXES.csv`` (format in :mod:`calib.io.fixes`) replaces any ground truth of the
  logs; ``--reference fixes`` declares the logs' own ground truth as fixes (a TUM file beside
  each CSV run, or ``--ground-truth``, with just those lines, or sparse poses in an MCAP log);
- ``--fix-sigma-mm`` and ``--fix-sigma-deg`` are the fixes' noise (defaults
  :data:`~calib.pose_fixes.DEFAULT_FIX_SIGMA_MM` and
  :data:`~calib.pose_fixes.DEFAULT_FIX_SIGMA_DEG`);
- ``--gyro`` ties the heading between the fixes with the runs' yaw-rate gyro (``/imu`` of an
  MCAP log, ``imu.csv`` beside a CSV run), ``--gyro-noise`` per sample, pose variables every
  ``--gyro-step`` seconds; the gyro's samples are read as the rate at their stamps;
- without ``--estimator`` the back end is :data:`~calib.pose_fixes.FIXES_ESTIMATOR`, not the
  ``auto`` choice; given explicitly, ``--estimator`` is used as asked.

The ``calibrate`` command calls :func:`add_fix_arguments` when it builds its parser (after the
estimation arguments) and :func:`fix_ground_truth` once the logs are read.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from calib.cli.common import (
    check_outputs,
    command_inputs,
    deferred_argument,
    deferred_type,
    estimation_defaults,
    positive_float,
)
from calib.errors import InputError
from calib.pose_fixes import (
    DEFAULT_FIX_SIGMA_DEG,
    DEFAULT_FIX_SIGMA_MM,
    FIXES_ESTIMATOR,
    FixSettings,
    fix_calibration,
)
from calib.runlog import RunLog

if TYPE_CHECKING:
    from calib.estimate import EstimationOptions

__all__ = ["DEFAULT_FIX_SIGMA_DEG", "DEFAULT_FIX_SIGMA_MM", "FIXES_ESTIMATOR", "REFERENCES",
           "add_fix_arguments", "fix_ground_truth"]

#: Kinds of ground truth ``--reference`` accepts (as ``omnical plan --reference``).
REFERENCES = ("mocap", "fixes")


class _DefaultName(str):
    """The ``--estimator`` default, told apart from the same name given on the command line."""

    __slots__ = ()


def _gyro_step_type() -> Callable[[str], float]:
    """The ``--gyro-step`` type: positive, at least the estimator's shortest step (which loads
    with the estimators, so only when the flag is given)."""
    from calib.estimate.options import MIN_GYRO_STEP_S

    return positive_float("--gyro-step", 1e3, at_least=MIN_GYRO_STEP_S)


def add_fix_arguments(p: argparse.ArgumentParser) -> None:
    """The ``pose fixes`` argument group (call after the estimation arguments).

    Adds ``--reference``, ``--fixes``, ``--fix-sigma-mm`` and ``--fix-sigma-deg``, and marks the
    ``--estimator`` default so that :func:`fix_ground_truth` can tell it from an explicit
    choice.
    """
    g = p.add_argument_group(
        "pose fixes", "ground truth measured by hand: a few poses per run (at least its start "
        "and its end), instead of motion capture")
    g.add_argument("--reference", choices=REFERENCES,
                   help="kind of the logs' ground truth: mocap (dense, the default) or fixes "
                        "(a few poses per run, e.g. a two-line TUM file beside each run); "
                        "--fixes implies fixes")
    g.add_argument("--fixes", metavar="FIXES.csv",
                   help="pose fixes of every run, rows run,t_s,x_m,y_m,yaw_deg (t_s in the "
                        "log's clock, or start / end); replaces the logs' ground truth")
    g.add_argument("--fix-sigma-mm", type=positive_float("--fix-sigma-mm", 1e3),
                   help=f"position noise std of a fix per axis (mm), default "
                        f"{DEFAULT_FIX_SIGMA_MM:g}")
    g.add_argument("--fix-sigma-deg", type=positive_float("--fix-sigma-deg", 1e3),
                   help=f"heading noise std of a fix (deg), default {DEFAULT_FIX_SIGMA_DEG:g}")
    g.add_argument("--gyro", action="store_true",
                   help="also use the runs' yaw-rate gyro between the fixes (its scale error, "
                        "delay and a bias per run are estimated too)")
    deferred_argument(g, "--gyro-noise", type=positive_float("--gyro-noise", 1e3),
                      metavar="RADPS", resolve=lambda: estimation_defaults()["gyro_noise"],
                      is_default=False,
                      help="white noise std of a gyro sample, rad/s, default {default:g}")
    deferred_argument(g, "--gyro-step", type=deferred_type("--gyro-step", _gyro_step_type),
                      metavar="S",
                      resolve=lambda: estimation_defaults()["gyro_step"], is_default=False,
                      help="spacing of the pose variables the gyro ties between the fixes, s, "
                           "default {default:g}")
    default = p.get_default("estimator")
    if isinstance(default, str):
        p.set_defaults(estimator=_DefaultName(default))


def _reference(args: argparse.Namespace) -> str:
    ref = getattr(args, "reference", None)
    if getattr(args, "fixes", None):
        if ref == "mocap":
            raise InputError("--fixes gives pose fixes: it cannot go with --reference mocap")
        return "fixes"
    return ref or "mocap"


def fix_ground_truth(args: argparse.Namespace, runs: Sequence[RunLog],
                     options: EstimationOptions, log: Callable[[str], None] = lambda m: None,
                     ) -> tuple[list[RunLog], EstimationOptions]:
    """The runs and options of ``calibrate`` with the pose fixes of :func:`add_fix_arguments`.

    With mocap (no ``--fixes``, no ``--reference fixes``) the runs and options are returned
    unchanged. With fixes, every run's ground truth is declared as fixes
    (:func:`calib.estimate.problem.as_fixes`; from the ``--fixes`` file if given), the mocap
    noise of ``options`` becomes the fix noise and ``estimate_noise`` is turned off. Sets
    ``args.estimator`` to a plain name: :data:`FIXES_ESTIMATOR` for fixes if it was not given.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``calibrate`` arguments (``--output`` and ``--report`` are checked against
        the fixes file).
    runs : sequence of RunLog
        The runs read from the logs.
    options : EstimationOptions
    log : callable
        Receives progress lines.

    Returns
    -------
    runs : list of RunLog
    options : EstimationOptions

    Raises
    ------
    InputError
        For ``--fix-sigma-*`` without fixes, ``--fixes`` with ``--reference mocap``, fixes with
        ``--clock-offset``, an output on the fixes file, or fixes that do not match the runs.
    LogFormatError
        For a fixes file that is not in the format of :mod:`calib.io.fixes`.
    """
    estimator = getattr(args, "estimator", None)
    ref = _reference(args)
    sigma_mm, sigma_deg = getattr(args, "fix_sigma_mm", None), getattr(args, "fix_sigma_deg", None)
    gyro = bool(getattr(args, "gyro", False))
    gyro_noise, gyro_step = getattr(args, "gyro_noise", None), getattr(args, "gyro_step", None)
    if ref == "mocap":
        if isinstance(estimator, str):
            args.estimator = str(estimator)
        given = [f for f, v in (("--fix-sigma-mm", sigma_mm), ("--fix-sigma-deg", sigma_deg))
                 if v is not None]
        if given:
            raise InputError(f"{given[0]} is the noise of pose fixes: give it with --fixes "
                             "FIXES.csv or --reference fixes")
        if gyro:
            raise InputError("--gyro is used between pose fixes (give --fixes FIXES.csv or "
                             "--reference fixes): motion capture measures the heading already")
        return list(runs), options
    if not gyro:
        given = [f for f, v in (("--gyro-noise", gyro_noise), ("--gyro-step", gyro_step))
                 if v is not None]
        if given:
            raise InputError(f"{given[0]} is a setting of the gyro: give it with --gyro")
    if options.clock_offset:
        raise InputError("--clock-offset cannot be estimated from pose fixes (the robot stands "
                         "still on its marks): drop it")
    table = None
    if args.fixes:
        from calib.io.fixes import read_fixes  # the readers load when a command runs

        outputs = [(getattr(args, "output", None), "file"), (getattr(args, "report", None),
                                                             "folder")]
        check_outputs(command_inputs((), [args.fixes]), [(o, k) for o, k in outputs if o])
        table = read_fixes(args.fixes)
    settings = FixSettings(
        sigma_mm=DEFAULT_FIX_SIGMA_MM if sigma_mm is None else float(sigma_mm),
        sigma_deg=DEFAULT_FIX_SIGMA_DEG if sigma_deg is None else float(sigma_deg),
        gyro=gyro, gyro_sigma_radps=None if gyro_noise is None else float(gyro_noise),
        gyro_step_s=None if gyro_step is None else float(gyro_step))
    asked = None if isinstance(estimator, _DefaultName) or estimator is None else str(estimator)
    fixed = fix_calibration(runs, options, settings, table=table, estimator=asked,
                            table_source=str(args.fixes))
    args.estimator = fixed.estimator
    for note in fixed.notes:
        log(f"calibrate: {note}")
    return fixed.runs, fixed.options
