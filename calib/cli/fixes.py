"""Pose fixes on the command line: ``omnical calibrate --fixes FIXES.csv`` or ``--reference fixes``.

A calibration without motion capture: a few poses per run measured by hand (at least the start
and the end, on floor marks), either

- one fixes file naming runs and stamps (``--fixes FIXES.csv``, format in
  :mod:`calib.io.fixes`), which replaces any ground truth of the logs, or
- the logs' own ground truth declared as fixes (``--reference fixes``): a TUM file beside each
  CSV run (or ``--ground-truth``) with just those lines, or sparse poses in an MCAP log.

The fixes have their own noise (``--fix-sigma-mm``, ``--fix-sigma-deg``; defaults
:data:`DEFAULT_FIX_SIGMA_MM` and :data:`DEFAULT_FIX_SIGMA_DEG`), which replaces the mocap noise
of the estimation options; the noise levels are kept as given (variance components cannot
estimate them from two poses a run). A clock offset cannot be estimated from fixes (the robot
stands still on its marks).

With ``--gyro`` the runs' yaw-rate gyro (``/imu`` of an MCAP log, ``imu.csv`` beside a CSV run)
ties the heading between the fixes: pose variables at knots ``--gyro-step`` seconds apart, the
gyro's heading change between consecutive ones, the gyro's scale error and delay (how late its
stamps are on the encoders' clock) and a gyro bias per run estimated with the calibration
(:mod:`calib.estimate.terms`); ``--gyro-noise`` is its white noise per sample. The gyro's
samples are read as the rate at their stamps. Without ``--gyro`` a gyro in the logs is not used
(a line in the log says so).

Without ``--estimator`` the back end for fixes is ``graph`` (:data:`FIXES_ESTIMATOR`), not
the ``auto`` choice: its refit with ``windowed`` takes each span between two fixes as one window
with the poses held at the fixes, which on the OptiOdom sample with a fix every 10 s
dead-reckons the held-out runs worse than the nominal robot (0.185 m against 0.159 m; ``graph``
0.063 m). For two fixes a run the three back ends have the same objective. GTSAM can report a
nearly singular but well-posed fixes problem singular: then ``--estimator lsq`` solves the same
objective with scipy. Given explicitly, ``--estimator`` is
used as asked.

The ``calibrate`` command calls :func:`add_fix_arguments` when it builds its parser (after the
estimation arguments) and :func:`fix_ground_truth` once the logs are read.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import replace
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
from calib.runlog import RunLog

if TYPE_CHECKING:
    from calib.estimate import EstimationOptions

__all__ = ["DEFAULT_FIX_SIGMA_DEG", "DEFAULT_FIX_SIGMA_MM", "FIXES_ESTIMATOR", "REFERENCES",
           "add_fix_arguments", "fix_ground_truth"]

#: Kinds of ground truth ``--reference`` accepts (as ``omnical plan --reference``).
REFERENCES = ("mocap", "fixes")
#: Default noise of a hand-measured fix: position std per axis (mm) and heading std (deg).
DEFAULT_FIX_SIGMA_MM = 2.0
DEFAULT_FIX_SIGMA_DEG = 0.5
#: The back end for fixes when ``--estimator`` is not given (see the module docstring).
FIXES_ESTIMATOR = "graph"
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
    if isinstance(estimator, _DefaultName):
        args.estimator = FIXES_ESTIMATOR
    elif isinstance(estimator, str):
        args.estimator = str(estimator)
    if options.clock_offset:
        raise InputError("--clock-offset cannot be estimated from pose fixes (the robot stands "
                         "still on its marks): drop it")
    from calib.estimate.problem import as_fixes  # the estimators load when a command runs
    from calib.io.fixes import apply_fixes, read_fixes

    out = list(runs)
    if args.fixes:
        outputs = [(getattr(args, "output", None), "file"), (getattr(args, "report", None),
                                                             "folder")]
        check_outputs(command_inputs((), [args.fixes]), [(o, k) for o, k in outputs if o])
        table = read_fixes(args.fixes)
        replaced = sum(r.has_ground_truth for r in out)
        out = apply_fixes(out, table)
        log(f"calibrate: {len(table.fixes)} pose fixes of {len(out)} runs from {args.fixes}"
            + (f" (they replace the logs' own ground truth of {replaced} runs)" if replaced
               else ""))
    out = [as_fixes(r) for r in out]
    mm = DEFAULT_FIX_SIGMA_MM if sigma_mm is None else float(sigma_mm)
    deg = DEFAULT_FIX_SIGMA_DEG if sigma_deg is None else float(sigma_deg)
    noise = replace(options.noise, sigma_pos_m=mm * 1e-3, sigma_yaw_deg=deg)
    options = replace(options, noise=noise, estimate_noise=False)
    log(f"calibrate: ground truth as pose fixes at {mm:g} mm / {deg:g} deg; noise levels "
        f"kept as given (slip {noise.slip_sigma:g} per {noise.slip_tau_s * 1e3:g} ms), "
        f"estimator {args.estimator}")
    if gyro:
        with_gyro = [r.name for r in out if r.gyro_t.size >= 2]
        if not with_gyro:
            raise InputError("--gyro: none of the runs has a gyro (an /imu topic in MCAP, "
                             "imu.csv beside a CSV run)")
        if args.estimator == "windowed":
            raise InputError("--gyro needs pose variables between the fixes: use --estimator "
                             "graph or lsq, not windowed")
        sigma = estimation_defaults()["gyro_noise"] if gyro_noise is None else float(gyro_noise)
        step = estimation_defaults()["gyro_step"] if gyro_step is None else float(gyro_step)
        options = replace(options, noise=replace(options.noise, gyro_sigma_radps=sigma),
                          gyro=True, gyro_step_s=step)
        log(f"calibrate: gyro of {len(with_gyro)} of {len(out)} runs between the fixes "
            f"({sigma:g} rad/s per sample, pose variables every {step:g} s; its scale error, "
            "delay and a bias per run estimated)")
    elif any(r.gyro_t.size for r in out):
        log("calibrate: the runs carry a gyro; not used without --gyro (encoders and pose "
            "fixes only)")
    return out, options
