"""Evaluation studies that the demo, the notebooks and the validation batches share.

- :func:`evaluate_robots`: dead-reckoning errors of several robots on the same runs;
- :func:`filter_track_at_truth`, :class:`FilterCase`, :func:`filter_runs`: the odometry filter
  run with each robot (with and without its gyro and consider covariance) and compared with
  the ground truth;
- :class:`RealRobotStudy`, :func:`optiodom_study`: a calibration of the real OptiOdom omni3
  robot on some of its sessions, evaluated on others (:data:`OPTIODOM_TRAIN`,
  :data:`OPTIODOM_TEST`: the sample README's reference split, and :data:`LIN_ET_AL`, its
  published baseline).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import EstimateUnreliable, InputError
from calib.estimate import CalibrationResult, EstimationOptions, NoiseModel, calibrate
from calib.evaluate import RunErrors, dead_reckon_run, position_errors, summarise, track_errors
from calib.io import read_logs, read_optiodom_robot
from calib.odometry.batch import run_batch
from calib.odometry.ekf import GyroNoise, OdometryConfig
from calib.odometry.runs import OdometryRun
from calib.robot import Calibration, Robot
from calib.runlog import RunLog
from calib.types import Array, EstimatorName, PathLike

REPO = Path(__file__).resolve().parents[1]

#: The README's reference split of the OptiOdom omni3 sample (session folders).
OPTIODOM_TRAIN = ("square/221220201934", "circular/221220201701")
OPTIODOM_TEST = ("joystick/221220202228", "circular/221220201643", "circular/221220201716")
#: The README's options for it (``--model per-wheel --estimator windowed --mocap-sigma-mm 1
#: --mocap-sigma-deg 0.3 --slip 0.05``).
OPTIODOM_OPTIONS = EstimationOptions(model="per-wheel", noise=NoiseModel(1e-3, 0.3, 0.05))
OPTIODOM_ESTIMATOR: EstimatorName = "windowed"
#: Lin et al.'s calibration of the same robot on the same test runs (the README's 'Figures').
LIN_ET_AL = {"mean_final_position_m": 0.077, "max_final_position_m": 0.264,
             "mean_final_heading_deg": 4.5}


def shared_optiodom() -> Path:
    """Where the shared OptiOdom sample is expected: ``$OMNICAL_SHARED/datasets/optiodom-omni3``
    (default ``../shared`` beside the checkout, as the tests look for it)."""
    shared = Path(os.environ.get("OMNICAL_SHARED", REPO.parent / "shared"))
    return shared / "datasets" / "optiodom-omni3"


# --------------------------------------------------------------------------- evaluation
def evaluate_robots(runs: Sequence[RunLog],
                    robots: Mapping[str, Robot]) -> dict[str, list[RunErrors]]:
    """Dead-reckoning errors of each robot on each run (:func:`calib.evaluate.track_errors`).

    Parameters
    ----------
    runs : sequence of RunLog
        Runs with ground truth.
    robots : mapping of str to Robot
        Label -> robot (``"nominal"``, ``"calibrated"``, ...).

    Returns
    -------
    dict of str to list of RunErrors
        Per label, one entry per run in order.
    """
    return {label: [track_errors(r.name, *dead_reckon_run(r, robot)) for r in runs]
            for label, robot in robots.items()}


def filter_track_at_truth(log: RunLog, run: OdometryRun) -> tuple[Array, Array, Array]:
    """An odometry track sampled at the ground-truth stamps it spans.

    Parameters
    ----------
    log : RunLog
        The run the filter was run on, with ground truth.
    run : OdometryRun
        Its filtered track, in the world frame (started at the ground-truth pose).

    Returns
    -------
    t : ndarray, shape (M,)
        Ground-truth stamps inside the track's span, s.
    estimate, truth : ndarray, shape (M, 3)
        Track (linearly interpolated, heading unwrapped) and ground truth (heading unwrapped),
        as :func:`calib.evaluate.track_errors` takes them.

    Raises
    ------
    InputError
        If fewer than two ground-truth stamps fall inside the track.
    """
    tr = run.track
    keep = (log.gt_t >= tr.t[0]) & (log.gt_t <= tr.t[-1])
    if keep.sum() < 2:
        raise InputError(f"run {log.name!r}: the ground truth does not overlap the track")
    t = log.gt_t[keep]
    heading = np.unwrap(tr.pose[:, 2])
    est = np.column_stack([np.interp(t, tr.t, tr.pose[:, 0]), np.interp(t, tr.t, tr.pose[:, 1]),
                           np.interp(t, tr.t, heading)])
    truth = log.gt_pose[keep].copy()
    truth[:, 2] = np.unwrap(truth[:, 2])
    est[:, 2] += 2 * np.pi * np.round((truth[0, 2] - est[0, 2]) / (2 * np.pi))
    return t, est, truth


def _start_pose(log: RunLog) -> Array:
    """The ground-truth pose at the first encoder stamp (clamped to the ground truth's span)."""
    t0 = log.enc_t[0]
    heading = np.unwrap(log.gt_pose[:, 2])
    return np.array([np.interp(t0, log.gt_t, log.gt_pose[:, 0]),
                     np.interp(t0, log.gt_t, log.gt_pose[:, 1]), np.interp(t0, log.gt_t, heading)])


@dataclass(frozen=True)
class FilterCase:
    """One odometry-filter configuration run over one log, against its ground truth.

    Attributes
    ----------
    label : str
        ``"<robot>, encoders"`` or ``"<robot>, encoders + gyro"``.
    errors : RunErrors
        Errors of the track at the ground-truth stamps (:func:`filter_track_at_truth`).
    final_position_std_m : float
        The filter's own final position standard deviation, ``sqrt(trace)`` of the xy block.
    gated_samples, slip_events : int
        What the slip gate down-weighted (:class:`calib.odometry.runs.OdometrySummary`).
    t : ndarray, shape (M,)
    position_error_m, position_std_m : ndarray, shape (M,)
        Error and the filter's position std over time, m (for plots).
    """

    label: str
    errors: RunErrors
    final_position_std_m: float
    gated_samples: int
    slip_events: int
    t: Array = field(repr=False)
    position_error_m: Array = field(repr=False)
    position_std_m: Array = field(repr=False)

    def as_dict(self) -> dict[str, Any]:
        """The figures (no arrays) for tables and JSON."""
        return {"label": self.label, **self.errors.as_dict(),
                "final_position_std_m": self.final_position_std_m,
                "gated_samples": self.gated_samples, "slip_events": self.slip_events}


def filter_runs(log: RunLog, robots: Mapping[str, Robot | Calibration],
                gyro: Sequence[bool] = (False, True)) -> list[FilterCase]:
    """Run the odometry EKF over a log for each robot, with and without the gyro.

    Each filter starts at the ground-truth pose of the first encoder stamp; a
    :class:`calib.robot.Calibration` brings its parameter covariance (consider treatment,
    :meth:`calib.odometry.ekf.OdometryConfig.from_calibration`), a plain robot is taken as exact.
    Uses the batched path (:func:`calib.odometry.batch.run_batch`).

    Parameters
    ----------
    log : RunLog
        With ground truth (and a gyro stream for the gyro cases).
    robots : mapping of str to Robot or Calibration
    gyro : sequence of bool
        Which cases to run; ``True`` needs a gyro in the log.

    Returns
    -------
    list of FilterCase
        Robot-major, gyro-minor order.

    Raises
    ------
    InputError
        If a gyro case is asked of a log without gyro.
    """
    if any(gyro) and log.gyro_t.size == 0:
        raise InputError(f"run {log.name!r} has no gyro for the encoders + gyro filter")
    start = _start_pose(log)[None, :]
    out = []
    for name, robot in robots.items():
        for use_gyro in gyro:
            g = GyroNoise() if use_gyro else None
            if isinstance(robot, Calibration):
                config = OdometryConfig.from_calibration(robot, gyro=g)
            else:
                config = OdometryConfig.for_robot(robot, gyro=g)
            (run,) = run_batch([log], config, start)
            t, est, truth = filter_track_at_truth(log, run)
            cov = run.track.pose_cov
            std = np.sqrt(np.interp(t, run.track.t, cov[:, 0, 0] + cov[:, 1, 1]))
            label = f"{name}, encoders" + (" + gyro" if use_gyro else "")
            out.append(FilterCase(label, track_errors(log.name, t, est, truth), float(std[-1]),
                                  run.summary.gated_samples, len(run.summary.slip_events), t,
                                  position_errors(est, truth), std))
    return out


# --------------------------------------------------------------------------- real robot
@dataclass(frozen=True)
class RealRobotStudy:
    """The OptiOdom reference split: calibration on the train sessions, errors on the test runs.

    Attributes
    ----------
    result : CalibrationResult
    nominal : Robot
        The robot of the session metadata (the starting point of the calibration).
    train, test : list of RunLog
    errors : dict of str to list of RunErrors
        ``"nominal"`` (the ``optiodom-omni3`` preset, as the README's baseline) and
        ``"calibrated"`` on the test runs.
    seconds : float
        Wall time of reading, calibrating and evaluating, s.
    train_sessions, test_sessions : tuple of str
        The session folders of ``train`` and ``test``.
    """

    result: CalibrationResult
    nominal: Robot
    train: list[RunLog]
    test: list[RunLog]
    errors: dict[str, list[RunErrors]]
    seconds: float
    train_sessions: tuple[str, ...] = OPTIODOM_TRAIN
    test_sessions: tuple[str, ...] = OPTIODOM_TEST

    @property
    def reference_split(self) -> bool:
        """Whether the test runs are the README's (so Lin et al.'s figures compare)."""
        return self.test_sessions == OPTIODOM_TEST

    def summary(self) -> dict[str, dict[str, float]]:
        """Mean and max final errors of ``nominal`` and ``calibrated``, and ``lin_et_al``
        (:data:`LIN_ET_AL`) when the test runs are the reference split's."""
        keys = tuple(LIN_ET_AL)
        out = {label: {k: summarise(e)[k] for k in keys} for label, e in self.errors.items()}
        if self.reference_split:
            out["lin_et_al"] = dict(LIN_ET_AL)
        return out


def optiodom_study(root: PathLike, train: Sequence[str] = OPTIODOM_TRAIN,
                   test: Sequence[str] = OPTIODOM_TEST,
                   options: EstimationOptions = OPTIODOM_OPTIONS,
                   estimator: EstimatorName = OPTIODOM_ESTIMATOR) -> RealRobotStudy:
    """Calibrate the OptiOdom omni3 robot on ``train`` and evaluate it on ``test``.

    The same as the README's ``omnical calibrate ... --estimator windowed`` and
    ``omnical evaluate ... --baseline optiodom-omni3``.

    Parameters
    ----------
    root : path-like
        The ``optiodom-omni3`` folder (:func:`shared_optiodom`).
    train, test : sequence of str
        Session folders under ``root``.
    options : EstimationOptions
    estimator : {"graph", "lsq", "windowed"}

    Returns
    -------
    RealRobotStudy

    Raises
    ------
    EstimateUnreliable
        If the calibration is not reliable.
    """
    t0 = time.perf_counter()
    base = Path(root)
    nominal = read_optiodom_robot(base / train[0])
    train_runs = read_logs([base / s for s in train], nominal)
    test_runs = read_logs([base / s for s in test], nominal)
    result = calibrate(train_runs, nominal, options, estimator)
    if not result.reliable:
        raise EstimateUnreliable("the OptiOdom split cannot determine the calibration: "
                                 + "; ".join(result.messages))
    errors = evaluate_robots(test_runs, {"nominal": Robot.preset("optiodom-omni3"),
                                         "calibrated": result.calibration.robot})
    return RealRobotStudy(result, nominal, train_runs, test_runs, errors,
                          time.perf_counter() - t0, tuple(train), tuple(test))
