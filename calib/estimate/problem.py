"""Prepared data and the parameter layout the estimators work on.

A :class:`RunData` turns a :class:`calib.runlog.RunLog` into what the residuals need: mocap poses
(yaw unwrapped) and, for a clock offset ``delta`` (encoder time = mocap time + delta), wheel angle
increments on the union of mocap stamps and encoder stamps, each tagged with the mocap interval
(window) it belongs to. :class:`Layout` names the entries of the full estimation vector.

Ground truth comes in two kinds. *Mocap* is dense (a pose every few ms), and a run needs at least
:data:`MIN_SAMPLES` of them. *Pose fixes* are a few poses measured by hand (on floor marks, with a
tape measure), at least :data:`MIN_FIXES` per run: typically the start and the end pose. A run's
ground truth is declared as fixes by ``meta[GROUND_TRUTH_KEY] == "fixes"`` on its
:class:`~calib.runlog.RunLog` (:func:`as_fixes`); the estimators then treat it the same way (one
odometry span between consecutive fixes), but what reads the ground truth along the run (the
linear initialiser, the excitation summary) uses the nominal dead reckoning instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from calib import kinematics, se2
from calib._typing import Array, IntArray
from calib.errors import EstimateUnreliable, EstimationError
from calib.estimate.options import EstimationOptions
from calib.robot import Robot
from calib.runlog import RunLog

#: Fewest mocap samples a run needs inside the encoder span.
MIN_SAMPLES = 20

#: Fewest pose fixes a run needs inside the encoder span (its start and its end).
MIN_FIXES = 2

#: The :attr:`calib.runlog.RunLog.meta` key that declares the kind of a run's ground truth.
GROUND_TRUTH_KEY = "ground_truth"

#: Kinds of ground truth (values of ``meta[GROUND_TRUTH_KEY]``; absent means ``mocap``).
GROUND_TRUTH_KINDS = ("mocap", "fixes")


def as_fixes(run: RunLog) -> RunLog:
    """The run with its ground truth declared as pose fixes (``meta[GROUND_TRUTH_KEY]``)."""
    return replace(run, meta={**run.meta, GROUND_TRUTH_KEY: "fixes"})


def is_fixes(run: RunLog) -> bool:
    """Whether the run's ground truth is declared as pose fixes.

    Raises
    ------
    EstimationError
        If ``meta[GROUND_TRUTH_KEY]`` is set to something other than ``mocap`` or ``fixes``.
    """
    kind = run.meta.get(GROUND_TRUTH_KEY, "mocap")
    if kind not in GROUND_TRUTH_KINDS:
        raise EstimationError(f"{run.source}: run {run.name!r} declares its ground truth as "
                              f"{kind!r}; expected one of {GROUND_TRUTH_KINDS}")
    return bool(kind == "fixes")


@dataclass(frozen=True)
class Layout:
    """Names and positions of the entries of the full estimation vector ``p``."""

    model: kinematics.ParamModel
    marker: bool
    clock_runs: int  # number of clock-offset entries (0 when not estimated)

    @property
    def n_model(self) -> int:
        """Number of kinematic parameters."""
        return self.model.size

    @property
    def size(self) -> int:
        """Total length of ``p``."""
        return self.n_model + (2 if self.marker else 0) + self.clock_runs

    @property
    def marker_slice(self) -> slice:
        """Where ``(x_m, y_m)`` sit (empty without a marker offset)."""
        return slice(self.n_model, self.n_model + (2 if self.marker else 0))

    def clock_index(self, run: int) -> int | None:
        """Index of run ``run``'s clock offset, or None."""
        if not self.clock_runs:
            return None
        return self.n_model + (2 if self.marker else 0) + run

    @property
    def names(self) -> tuple[str, ...]:
        """Entry names: model names, then ``marker_x``, ``marker_y``, ``clock_<k>``."""
        extra = ("marker_x", "marker_y") if self.marker else ()
        clocks = tuple(f"clock_{k + 1}" for k in range(self.clock_runs))
        return (*self.model.names, *extra, *clocks)

    def marker_xy(self, p: Array) -> Array:
        """``(x_m, y_m)`` from ``p`` (zeros without a marker offset)."""
        return p[self.marker_slice] if self.marker else np.zeros(2)

    def clock(self, p: Array, run: int) -> float:
        """Clock offset of run ``run`` in s (0 when not estimated)."""
        k = self.clock_index(run)
        return 0.0 if k is None else float(p[k])


@dataclass(frozen=True)
class Grid:
    """Wheel angle increments of one run for a given clock offset."""

    phi: Array  # (N, n) increments, rad
    dt: Array  # (N,) s
    dphi_ddelta: Array  # (N, n) rad/s
    win: IntArray  # (N,) mocap interval index of each increment
    n_windows: int


@dataclass(frozen=True)
class RunData:
    """A run prepared for estimation.

    Attributes
    ----------
    name : str
    gt_t : ndarray, shape (M,)
        Mocap stamps inside the encoder span, s.
    gt_pose : ndarray, shape (M, 3)
        Mocap poses with yaw unwrapped.
    enc_t : ndarray, shape (E,)
    enc_phi : ndarray, shape (E, n)
        Cumulative wheel angles, rad, positive along the drive direction.
    ticks_per_rev : float
    fixes : bool
        The ground truth is pose fixes (a few poses measured by hand), not mocap.
    nominal_forward : ndarray, shape (3, n), or None
        Forward matrix of the nominal robot (body displacement per wheel angle increment, m/rad
        and rad/rad): the start of the fit and the dead reckoning of :meth:`nominal_path` when
        the ground truth is too sparse to follow the motion. None when not known.
    """

    name: str
    gt_t: Array
    gt_pose: Array
    enc_t: Array
    enc_phi: Array
    ticks_per_rev: float
    fixes: bool = False
    nominal_forward: Array | None = None

    @classmethod
    def from_log(cls, run: RunLog, robot: Robot, max_clock_offset_s: float = 0.0,
                 fixes: bool | None = None) -> RunData:
        """Check and prepare a run.

        Parameters
        ----------
        run : RunLog
        robot : Robot
            Nominal robot (encoder signs, ticks per revolution, :attr:`nominal_forward`).
        max_clock_offset_s : float
            Ground truth this close to the ends of the encoder span is dropped, s.
        fixes : bool, optional
            The ground truth is pose fixes (at least :data:`MIN_FIXES` per run) rather than
            mocap (at least :data:`MIN_SAMPLES`); default: as the run declares it
            (:func:`is_fixes`).

        Raises
        ------
        EstimationError
            Without ground truth, or without overlap of encoder and mocap time (exit code 2).
        EstimateUnreliable
            When the run is too short (exit code 1).
        """
        fixes = is_fixes(run) if fixes is None else bool(fixes)
        if not run.has_ground_truth:
            raise EstimationError(f"{run.source}: run {run.name!r} has no ground-truth poses")
        if fixes and run.gt_t.size < MIN_FIXES:
            raise EstimateUnreliable(
                f"{run.source}: run {run.name!r} has {run.gt_t.size} pose fix; at least "
                f"{MIN_FIXES} (its start and its end) are needed")
        lo, _ = run.overlap()
        if not np.isfinite(lo):
            raise EstimationError(
                f"{run.source}: encoder time [{run.enc_t[0]:.3f}, {run.enc_t[-1]:.3f}] s and "
                f"ground-truth time [{run.gt_t[0]:.3f}, {run.gt_t[-1]:.3f}] s of run "
                f"{run.name!r} do not overlap"
            )
        margin = max_clock_offset_s
        keep = (run.gt_t >= run.enc_t[0] + margin) & (run.gt_t <= run.enc_t[-1] - margin)
        if fixes and keep.sum() < MIN_FIXES:
            raise EstimateUnreliable(
                f"{run.source}: run {run.name!r} has {int(keep.sum())} pose fixes inside the "
                f"encoder span [{run.enc_t[0]:.3f}, {run.enc_t[-1]:.3f}] s; at least "
                f"{MIN_FIXES} (its start and its end) are needed")
        if not fixes and keep.sum() < MIN_SAMPLES:
            # The input is fine, there is just too little of it: exit code 1, not 2.
            raise EstimateUnreliable(
                f"{run.source}: run {run.name!r} is too short to calibrate on: only "
                f"{int(keep.sum())} ground-truth samples inside the encoder span; at least "
                f"{MIN_SAMPLES} are needed (poses measured by hand: declare them as pose fixes)"
            )
        pose = run.gt_pose[keep].copy()
        pose[:, 2] = np.unwrap(pose[:, 2])
        phi = kinematics.ticks_to_angles(run.ticks, robot.ticks_per_rev, robot.encoder_sign)
        fmat = kinematics.forward_matrix(robot.wheel_matrix())
        return cls(run.name, run.gt_t[keep], pose, run.enc_t, phi, robot.ticks_per_rev, fixes,
                   fmat)

    def nominal_path(self, step_s: float = 0.5) -> Array:
        """Nominal dead reckoning from the first ground-truth pose, about every ``step_s``.

        Integrates the encoder increments inside the ground-truth span with
        :attr:`nominal_forward` (exact SE(2) arcs), heading continuous.

        Returns
        -------
        ndarray, shape (K, 3)
            Poses ``(x, y, theta)`` in m, m, rad at about ``step_s`` apart (K >= 2), from the
            first to the last ground-truth stamp.

        Raises
        ------
        EstimationError
            Without :attr:`nominal_forward`.
        """
        if self.nominal_forward is None:
            raise EstimationError(f"run {self.name!r}: no nominal robot to dead-reckon with")
        lo, hi = float(self.gt_t[0]), float(self.gt_t[-1])
        inner = self.enc_t[(self.enc_t > lo) & (self.enc_t < hi)]
        t = np.concatenate([[lo], inner, [hi]])
        phi = np.stack([np.interp(t, self.enc_t, self.enc_phi[:, j])
                        for j in range(self.enc_phi.shape[1])], axis=1)
        inc = np.diff(phi, axis=0) @ self.nominal_forward.T
        poses = se2.integrate(self.gt_pose[0], inc)
        poses[:, 2] = self.gt_pose[0, 2] + np.concatenate([[0.0], np.cumsum(inc[:, 2])])
        n_steps = max(1, round((hi - lo) / step_s))
        idx = np.searchsorted(t, np.linspace(lo, hi, n_steps + 1))
        return poses[np.clip(idx, 0, t.size - 1)]

    @property
    def n_windows(self) -> int:
        """Number of mocap intervals."""
        return self.gt_t.size - 1

    def grid(self, delta: float = 0.0) -> Grid:
        """Increments on the union of mocap stamps and (shifted) encoder stamps."""
        te = self.enc_t - delta
        inside = (te > self.gt_t[0]) & (te < self.gt_t[-1])
        t_all = np.concatenate([self.gt_t, te[inside]])
        is_gt = np.concatenate([np.ones(self.gt_t.size, bool), np.zeros(int(inside.sum()), bool)])
        order = np.argsort(t_all, kind="stable")
        t_all, is_gt = t_all[order], is_gt[order]
        # Encoder stamps that coincide with a mocap stamp add nothing.
        dup = np.concatenate([[False], np.diff(t_all) <= 1e-12])
        t_all, is_gt = t_all[~dup], is_gt[~dup]
        seg = np.clip(np.searchsorted(te, t_all, side="right") - 1, 0, te.size - 2)
        frac = (t_all - te[seg]) / (te[seg + 1] - te[seg])
        slope = (self.enc_phi[seg + 1] - self.enc_phi[seg]) / (te[seg + 1] - te[seg])[:, None]
        phi = self.enc_phi[seg] + frac[:, None] * (self.enc_phi[seg + 1] - self.enc_phi[seg])
        # d phi(t + delta) / d delta is the slope at mocap stamps; encoder knots move with delta.
        slope = np.where(is_gt[:, None], slope, 0.0)
        win = np.searchsorted(self.gt_t, t_all[:-1], side="right") - 1
        return Grid(np.diff(phi, axis=0), np.diff(t_all), np.diff(slope, axis=0), win,
                    self.n_windows)


def prepare_runs(
    runs: Sequence[RunLog], robot: Robot, options: EstimationOptions
) -> tuple[list[RunData], Layout]:
    """Prepare every run and the layout of the estimation vector."""
    if not runs:
        raise EstimationError("no runs to calibrate on")
    margin = 0.5 if options.clock_offset else 0.0
    if options.clock_offset and any(is_fixes(r) for r in runs):
        raise EstimationError("a clock offset cannot be estimated from pose fixes (the robot "
                              "stands still at each fix): drop the clock offset")
    data = [RunData.from_log(r, robot, margin) for r in runs]
    layout = Layout(
        kinematics.ParamModel.named(options.model, robot.n_wheels),
        options.marker_offset,
        len(data) if options.clock_offset else 0,
    )
    return data, layout


def window_group(run: RunData, window_s: float) -> int:
    """Mocap intervals per window of about ``window_s`` seconds (at least one)."""
    period = float(np.median(np.diff(run.gt_t)))
    return max(1, round(window_s / period))

