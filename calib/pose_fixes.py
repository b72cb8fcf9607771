"""Calibrating from pose fixes: what changes in the estimation when the ground truth is a few
poses per run measured by hand.

A calibration without motion capture takes a few poses per run (at least the start and the
end, on floor marks): a fixes file naming runs and stamps (:mod:`calib.io.fixes`), or the logs'
own sparse ground truth declared as fixes. :func:`fix_calibration` makes the runs and the
estimation options of such a calibration:

- every run's ground truth is declared as fixes (:func:`calib.estimate.problem.as_fixes`),
  from the fixes table when one is given (it replaces the logs' ground truth);
- the fixes' own noise (:class:`FixSettings`, defaults :data:`DEFAULT_FIX_SIGMA_MM` and
  :data:`DEFAULT_FIX_SIGMA_DEG`) replaces the mocap noise, and the noise levels are kept as
  given (variance components cannot estimate them from two poses a run);
- a clock offset is refused (the robot stands still on its marks);
- with a gyro, pose variables every ``gyro_step_s`` between the fixes, tied by the gyro's
  heading change, with its scale error, delay and a bias per run estimated;
- the back end is ``graph`` (:data:`FIXES_ESTIMATOR`) unless one is asked for: ``windowed``
  takes each span between two fixes as one window with the poses held at the fixes, which
  dead-reckons held-out runs worse than the nominal robot (``benchmarks/bench_fixes.py``); for
  two fixes a run the three back ends have the same objective, and ``lsq`` solves it with
  scipy where GTSAM calls a nearly singular but well-posed problem singular.

``omnical calibrate --fixes`` / ``--reference fixes`` (:mod:`calib.cli.fixes`) parses its flags
into a :class:`FixSettings` and prints the :attr:`FixCalibration.notes`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from calib.errors import InputError
from calib.runlog import RunLog

if TYPE_CHECKING:
    from calib.estimate import EstimationOptions
    from calib.io.fixes import FixTable

__all__ = ["DEFAULT_FIX_SIGMA_DEG", "DEFAULT_FIX_SIGMA_MM", "FIXES_ESTIMATOR", "FixCalibration",
           "FixSettings", "fix_calibration"]

#: Default noise of a hand-measured fix: position std per axis (mm) and heading std (deg).
DEFAULT_FIX_SIGMA_MM = 2.0
DEFAULT_FIX_SIGMA_DEG = 0.5
#: The back end for fixes when none is asked for (see the module docstring).
FIXES_ESTIMATOR = "graph"


@dataclass(frozen=True)
class FixSettings:
    """How the pose fixes are measured, and whether a gyro ties the heading between them.

    Attributes
    ----------
    sigma_mm : float
        Position noise std of a fix per axis, mm.
    sigma_deg : float
        Heading noise std of a fix, deg.
    gyro : bool
        Use the runs' yaw-rate gyro between the fixes.
    gyro_sigma_radps : float, optional
        White noise std of a gyro sample, rad/s (default the estimation options').
    gyro_step_s : float, optional
        Spacing of the pose variables the gyro ties, s (default the estimation options').
    """

    sigma_mm: float = DEFAULT_FIX_SIGMA_MM
    sigma_deg: float = DEFAULT_FIX_SIGMA_DEG
    gyro: bool = False
    gyro_sigma_radps: float | None = None
    gyro_step_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("sigma_mm", "sigma_deg", "gyro_sigma_radps", "gyro_step_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number, got {v!r}")
        if not self.gyro and (self.gyro_sigma_radps is not None or self.gyro_step_s is not None):
            raise InputError("gyro_sigma_radps and gyro_step_s are settings of the gyro: set "
                             "gyro too")


@dataclass(frozen=True)
class FixCalibration:
    """The runs, options and back end of a calibration from pose fixes.

    Attributes
    ----------
    runs : list of RunLog
        Every run's ground truth declared as fixes.
    options : EstimationOptions
    estimator : str
        The back end to use.
    notes : tuple of str
        What was decided, in words (for the log).
    """

    runs: list[RunLog]
    options: EstimationOptions
    estimator: str
    notes: tuple[str, ...]


def fix_calibration(runs: Sequence[RunLog], options: EstimationOptions,
                    settings: FixSettings | None = None, *, table: FixTable | None = None,
                    estimator: str | None = None, table_source: str = "the fixes table",
                    ) -> FixCalibration:
    """The runs and options of a calibration whose ground truth is pose fixes.

    Parameters
    ----------
    runs : sequence of RunLog
        The runs as read from the logs.
    options : EstimationOptions
        The estimation options as they would be for motion capture.
    settings : FixSettings, optional
    table : FixTable, optional
        Fixes of every run (they replace the logs' ground truth); without one, the logs'
        own ground truth is taken as the fixes.
    estimator : str, optional
        The back end asked for; None gives :data:`FIXES_ESTIMATOR`.
    table_source : str
        Where the table came from, for the notes.

    Returns
    -------
    FixCalibration

    Raises
    ------
    InputError
        A clock offset in ``options``, a gyro with the ``windowed`` back end or without any
        run that has one, or fixes that do not match the runs.
    """
    from calib.estimate.problem import as_fixes  # the estimators load when a calibration runs
    from calib.io.fixes import apply_fixes

    s = settings or FixSettings()
    chosen = FIXES_ESTIMATOR if estimator is None else estimator
    if options.clock_offset:
        raise InputError("a clock offset cannot be estimated from pose fixes (the robot stands "
                         "still on its marks): drop it")
    notes: list[str] = []
    out = list(runs)
    if table is not None:
        replaced = sum(r.has_ground_truth for r in out)
        out = apply_fixes(out, table)
        notes.append(f"{len(table.fixes)} pose fixes of {len(out)} runs from {table_source}"
                     + (f" (they replace the logs' own ground truth of {replaced} runs)"
                        if replaced else ""))
    out = [as_fixes(r) for r in out]
    noise = replace(options.noise, sigma_pos_m=s.sigma_mm * 1e-3, sigma_yaw_deg=s.sigma_deg)
    options = replace(options, noise=noise, estimate_noise=False)
    notes.append(f"ground truth as pose fixes at {s.sigma_mm:g} mm / {s.sigma_deg:g} deg; noise "
                 f"levels kept as given (slip {noise.slip_sigma:g} per "
                 f"{noise.slip_tau_s * 1e3:g} ms), estimator {chosen}")
    if s.gyro:
        with_gyro = [r.name for r in out if r.gyro_t.size >= 2]
        if not with_gyro:
            raise InputError("the gyro was asked for, but none of the runs has a gyro (an /imu "
                             "topic in MCAP, imu.csv beside a CSV run)")
        if chosen == "windowed":
            raise InputError("the gyro needs pose variables between the fixes: use the graph "
                             "or lsq back end, not windowed")
        sigma = (options.noise.gyro_sigma_radps if s.gyro_sigma_radps is None
                 else s.gyro_sigma_radps)
        step = options.gyro_step_s if s.gyro_step_s is None else s.gyro_step_s
        options = replace(options, noise=replace(options.noise, gyro_sigma_radps=sigma),
                          gyro=True, gyro_step_s=step)
        notes.append(f"gyro of {len(with_gyro)} of {len(out)} runs between the fixes ({sigma:g} "
                     f"rad/s per sample, pose variables every {step:g} s; its scale error, "
                     "delay and a bias per run estimated)")
    elif any(r.gyro_t.size for r in out):
        notes.append("the runs carry a gyro; not used unless asked for (encoders and pose "
                     "fixes only)")
    return FixCalibration(out, options, chosen, tuple(notes))
