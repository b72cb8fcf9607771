"""Dead-reckoning accuracy of a robot file on logged runs with ground truth.

Each run is dead-reckoned from its first ground-truth pose with exact SE(2) arcs (through the
calibration's mocap extrinsic, the fitted marker offset, when it has one), the ticks
taken at the ground-truth stamps (linear interpolation of the cumulative counts), and compared
with the ground truth: final and maximum position error and final heading error (the measures
OptiOdom reports), and APE and RPE as evo defines them (translation part, no alignment; RPE
between consecutive poses ``delta`` frames apart: ``|| trans((Q_i^-1 Q_j)^-1 (P_i^-1 P_j)) ||``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from calib import kinematics, se2
from calib.errors import EstimationError
from calib.robot import MocapExtrinsic, Robot
from calib.runlog import RunLog
from calib.types import Array


@dataclass(frozen=True)
class RunErrors:
    """Errors of one run's dead reckoning (m and deg)."""

    name: str
    duration_s: float
    path_length_m: float
    final_position_m: float
    max_position_m: float
    final_heading_deg: float
    ape_rmse_m: float
    rpe_rmse_m: float

    def as_dict(self) -> dict[str, float | str]:
        """Plain mapping for JSON and tables."""
        return asdict(self)


def dead_reckon_run(run: RunLog, robot: Robot,
                    extrinsic: MocapExtrinsic | None = None) -> tuple[Array, Array, Array]:
    """Dead-reckon a run at its ground-truth stamps inside the encoder span.

    The ticks are taken at the ground-truth stamps and integrated by
    :func:`calib.kinematics.dead_reckon`. With a mocap extrinsic ``M`` (the pose of the mocap
    body in the base frame, a calibration's fitted marker offset), the base starts at
    ``Z_0 M^-1`` and the track compared with the ground truth ``Z`` is the marker's, ``X M``;
    without one the base is taken to sit at the marker.

    Parameters
    ----------
    run : RunLog
        A run with encoders and ground truth.
    robot : Robot
        The robot (or calibration) whose wheel matrix and tick resolution integrate the ticks.
    extrinsic : MocapExtrinsic, optional
        Marker pose in the base frame (m, m, deg); None or all zeros for none.

    Returns
    -------
    t : ndarray, shape (M,)
        Ground-truth stamps, s.
    estimate : ndarray, shape (M, 3)
        Dead-reckoned marker poses, starting at the first ground-truth pose (heading
        unwrapped).
    truth : ndarray, shape (M, 3)
        Ground-truth poses (heading unwrapped).

    Raises
    ------
    EstimationError
        If the run has no ground truth or it does not overlap the encoder time.
    """
    if not run.has_ground_truth:
        raise EstimationError(f"{run.source}: run {run.name!r} has no ground truth to compare")
    keep = (run.gt_t >= run.enc_t[0]) & (run.gt_t <= run.enc_t[-1])
    if keep.sum() < 2:
        raise EstimationError(
            f"{run.source}: encoder and ground-truth time of run {run.name!r} do not overlap"
        )
    t = run.gt_t[keep]
    truth = run.gt_pose[keep].copy()
    truth[:, 2] = np.unwrap(truth[:, 2])
    m = np.zeros(3) if extrinsic is None else np.array(
        [extrinsic.x_m, extrinsic.y_m, np.radians(extrinsic.yaw_deg)])
    start = se2.compose(truth[0], se2.inverse(m))
    start[2] = truth[0, 2] - m[2]  # continuous heading, as the truth's
    base = kinematics.dead_reckon(robot.wheel_matrix(), np.diff(run.ticks_at(t), axis=0),
                                  robot.ticks_per_rev, robot.encoder_sign, start=start,
                                  continuous_heading=True)
    return t, marker_track(base, m), truth


def marker_track(base: Array, marker: Array) -> Array:
    """Poses ``X M`` of a body at ``marker`` in the base frame along base poses ``X``.

    Parameters
    ----------
    base : ndarray, shape (M, 3)
        Base poses (heading continuous).
    marker : ndarray, shape (3,)
        ``(x, y, yaw)`` of the body in the base frame, m and rad.

    Returns
    -------
    ndarray, shape (M, 3)
        Heading continuous (``base`` heading plus the marker yaw, not wrapped).
    """
    c, s = np.cos(base[:, 2]), np.sin(base[:, 2])
    return np.stack([base[:, 0] + c * marker[0] - s * marker[1],
                     base[:, 1] + s * marker[0] + c * marker[1], base[:, 2] + marker[2]], axis=1)


def position_errors(estimate: Array, truth: Array) -> Array:
    """Distance between estimated and true positions per pose, m.

    Parameters
    ----------
    estimate, truth : ndarray, shape (M, 3)

    Returns
    -------
    ndarray, shape (M,)
    """
    return np.hypot(*(estimate[:, :2] - truth[:, :2]).T)


def ape_rmse(estimate: Array, truth: Array) -> float:
    """evo's APE, translation part, no alignment: RMSE of the position differences (m)."""
    return float(np.sqrt(np.mean(position_errors(estimate, truth) ** 2)))


def rpe_rmse(estimate: Array, truth: Array, delta: int = 1) -> float:
    """evo's RPE, translation part, ``delta`` frames: RMSE of the relative-pose errors (m)."""
    if estimate.shape[0] <= delta:
        return float("nan")
    rel_e = se2.between(estimate[:-delta], estimate[delta:])
    rel_t = se2.between(truth[:-delta], truth[delta:])
    err = se2.between(rel_t, rel_e)
    return float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1))))


def track_errors(name: str, t: Array, est: Array, truth: Array, rpe_delta: int = 1) -> RunErrors:
    """All error measures of a dead-reckoned track against its ground truth.

    Parameters
    ----------
    name : str
    t : ndarray, shape (M,)
    est, truth : ndarray, shape (M, 3)
        As :func:`dead_reckon_run` returns them.
    rpe_delta : int
        RPE frame distance.

    Returns
    -------
    RunErrors
    """
    pos = position_errors(est, truth)
    length = float(np.sum(np.hypot(*np.diff(truth[:, :2], axis=0).T)))
    return RunErrors(
        name=name, duration_s=float(t[-1] - t[0]), path_length_m=length,
        final_position_m=float(pos[-1]), max_position_m=float(pos.max()),
        final_heading_deg=float(abs(np.degrees(se2.wrap_angle(est[-1, 2] - truth[-1, 2])))),
        ape_rmse_m=ape_rmse(est, truth), rpe_rmse_m=rpe_rmse(est, truth, rpe_delta),
    )


def summarise(errors: Sequence[RunErrors]) -> dict[str, float]:
    """Mean and max over runs of the measures OptiOdom reports."""
    fp = np.array([e.final_position_m for e in errors])
    fh = np.array([e.final_heading_deg for e in errors])
    return {
        "runs": len(errors),
        "mean_final_position_m": float(fp.mean()),
        "max_final_position_m": float(fp.max()),
        "mean_final_heading_deg": float(fh.mean()),
        "mean_max_position_m": float(np.mean([e.max_position_m for e in errors])),
        "mean_ape_rmse_m": float(np.mean([e.ape_rmse_m for e in errors])),
        "mean_rpe_rmse_m": float(np.mean([e.rpe_rmse_m for e in errors])),
    }
