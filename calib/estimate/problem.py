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
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from calib import kinematics, se2
from calib.budget import check_memory
from calib.errors import EstimateUnreliable, EstimationError
from calib.estimate.options import EstimationOptions
from calib.gyro_check import gyro_turn_problem
from calib.robot import Robot
from calib.runlog import RunLog
from calib.types import Array, IntArray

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
    #: Per run, whether its gyro is used (empty: no gyro). With any, ``p`` ends with the gyro
    #: scale error, the gyro's delay and one gyro bias per run that has it
    #: (:mod:`calib.estimate.residuals`).
    gyro: tuple[bool, ...] = ()

    @property
    def n_model(self) -> int:
        """Number of kinematic parameters."""
        return self.model.size

    @property
    def has_gyro(self) -> bool:
        """Whether any run's gyro is used."""
        return any(self.gyro)

    @property
    def n_gyro(self) -> int:
        """Gyro entries of ``p``: scale error, delay and one bias per gyro run (0 without)."""
        return 2 + sum(self.gyro) if self.has_gyro else 0

    @property
    def size(self) -> int:
        """Total length of ``p``."""
        return self.n_model + (2 if self.marker else 0) + self.clock_runs + self.n_gyro

    @property
    def gyro_scale_index(self) -> int | None:
        """Index of the gyro scale error, or None without a gyro."""
        if not self.has_gyro:
            return None
        return self.n_model + (2 if self.marker else 0) + self.clock_runs

    @property
    def gyro_delay_index(self) -> int | None:
        """Index of the gyro's delay (s, its stamps late on the encoders'), or None."""
        k = self.gyro_scale_index
        return None if k is None else k + 1

    def gyro_bias_index(self, run: int) -> int | None:
        """Index of run ``run``'s gyro bias, or None when its gyro is not used."""
        k = self.gyro_scale_index
        if k is None or not self.gyro[run]:
            return None
        return k + 2 + sum(self.gyro[:run])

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
        """Entry names: model names, then ``marker_x``, ``marker_y``, ``clock_<k>``, then
        ``gyro_scale_error``, ``gyro_delay_s`` and ``gyro_bias_<k>`` (run ``k``, rad/s) with a
        gyro."""
        extra = ("marker_x", "marker_y") if self.marker else ()
        clocks = tuple(f"clock_{k + 1}" for k in range(self.clock_runs))
        biases = (f"gyro_bias_{k + 1}" for k, g in enumerate(self.gyro) if g)
        gyro = ("gyro_scale_error", "gyro_delay_s", *biases) if self.has_gyro else ()
        return (*self.model.names, *extra, *clocks, *gyro)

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


#: A window between pose variables counts as covered by the gyro when it reaches at most this
#: many sample spacings beyond the gyro's first or last sample (:class:`GyroData`).
GYRO_END_SAMPLES = 10

#: A gap between gyro samples longer than this many median spacings is a dropout: a window
#: that overlaps it gets no gyro term (the rate across it is unknown, not linear).
GYRO_GAP_SAMPLES = 5


def gyro_gap_index(t: Array) -> IntArray:
    """Indices ``k`` of the gyro's dropouts: gaps ``t[k] -> t[k + 1]`` longer than
    :data:`GYRO_GAP_SAMPLES` median spacings (none with fewer than three stamps)."""
    t = np.asarray(t, dtype=float)
    if t.size < 3:
        return np.zeros(0, dtype=np.intp)
    d = np.diff(t)
    return np.flatnonzero(d > GYRO_GAP_SAMPLES * float(np.median(d)))


@dataclass(frozen=True)
class GyroData:
    """A run's yaw-rate gyro as the estimators use it: the integral of its rate between stamps.

    The rate is the piecewise-linear interpolant of the samples, held constant beyond the first
    and the last (as in :mod:`calib.odometry.gyro`); its integral over ``[t_a, t_b]`` is the
    heading change the gyro measures, with variance ``sigma^2 h (t_b - t_a)`` for white noise
    ``sigma`` per sample and sample spacing ``h`` (each sample weighs ``h`` in the integral).
    A window counts as covered when it reaches at most :data:`GYRO_END_SAMPLES` sample
    spacings beyond the samples (a gyro log that starts or ends a little after or before the
    encoders; the robot stands still on its fixes) and overlaps no dropout (a gap of more than
    :data:`GYRO_GAP_SAMPLES` spacings).

    Attributes
    ----------
    t : ndarray, shape (K,)
        Sample stamps, s, strictly increasing (K >= 2).
    rate : ndarray, shape (K,)
        Measured yaw rate, rad/s (bias and scale error included).
    variance_per_s : float
        Variance of the integral per second of integration, rad^2/s (``sigma^2 h``).
    """

    t: Array
    rate: Array
    variance_per_s: float

    @classmethod
    def from_samples(cls, t: Array, rate: Array, sigma_radps: float) -> GyroData:
        """From gyro samples and their white noise per sample (rad/s).

        Raises
        ------
        EstimationError
            With fewer than two samples, or a noise that is not positive.
        """
        t, rate = np.asarray(t, dtype=float), np.asarray(rate, dtype=float)
        if t.size < 2:
            raise EstimationError(f"a gyro needs at least two samples, got {t.size}")
        if not (np.isfinite(sigma_radps) and sigma_radps > 0):
            raise EstimationError(f"the gyro noise must be positive, got {sigma_radps!r} rad/s")
        if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
            raise EstimationError("gyro stamps must be finite and strictly increasing")
        h = float(np.median(np.diff(t)))
        return cls(t, rate, float(sigma_radps) ** 2 * h)

    @cached_property
    def _cumulative(self) -> Array:
        return np.concatenate([[0.0], np.cumsum(0.5 * (self.rate[1:] + self.rate[:-1])
                                                * np.diff(self.t))])

    def _angle(self, t: Array) -> Array:
        """Integral of the interpolated rate from ``t[0]`` to ``t``, rad (held beyond)."""
        before, after = t < self.t[0], t > self.t[-1]
        tc = np.clip(t, self.t[0], self.t[-1])
        j = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, self.t.size - 2)
        u = tc - self.t[j]
        slope = (self.rate[j + 1] - self.rate[j]) / (self.t[j + 1] - self.t[j])
        inside = self._cumulative[j] + self.rate[j] * u + 0.5 * slope * u * u
        return (inside + np.where(before, (t - self.t[0]) * self.rate[0], 0.0)
                + np.where(after, (t - self.t[-1]) * self.rate[-1], 0.0))

    @cached_property
    def spacing(self) -> float:
        """Median sample spacing, s."""
        return float(np.median(np.diff(self.t)))

    @cached_property
    def _gaps(self) -> tuple[Array, Array]:
        """Starts and ends of the dropouts (gaps over :data:`GYRO_GAP_SAMPLES` spacings), s."""
        k = gyro_gap_index(self.t)
        return self.t[k], self.t[k + 1]

    def covers(self, ta: Array, tb: Array, dropouts: bool = True) -> Array:
        """Whether ``[ta, tb]`` lies inside the gyro's span, up to :data:`GYRO_END_SAMPLES`
        spacings beyond its ends, and (with ``dropouts``) overlaps no dropout, bool, shape as
        ``ta``."""
        ta, tb = np.asarray(ta, dtype=float), np.asarray(tb, dtype=float)
        tol = GYRO_END_SAMPLES * self.spacing
        inside = (ta >= self.t[0] - tol) & (tb <= self.t[-1] + tol)
        if not dropouts:
            return inside
        starts, ends = self._gaps
        # Dropouts that begin before the window ends, less those over before it begins.
        overlap = np.searchsorted(starts, tb, side="left") - np.searchsorted(ends, ta,
                                                                             side="right")
        return inside & (overlap <= 0)

    def rate_at(self, t: Array) -> Array:
        """The interpolated rate at ``t`` (held beyond the samples), rad/s."""
        return np.interp(np.asarray(t, dtype=float), self.t, self.rate)

    def integral(self, ta: Array, tb: Array) -> Array:
        """Measured heading change over ``[ta, tb]`` (s, within :meth:`covers`), rad."""
        return self._angle(np.asarray(tb, dtype=float)) - self._angle(np.asarray(ta, dtype=float))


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
    gyro : GyroData or None
        The run's gyro, when the estimators use it (pose fixes with a gyro).
    knot_t : ndarray, shape (J,)
        Stamps of pose variables without a measurement of their own, between the fixes: the
        gyro's heading integral ties consecutive ones. Empty without a gyro.
    knot_pose : ndarray, shape (J, 3)
        Start values of those poses (the nominal dead reckoning between the fixes around each,
        :meth:`with_gyro`).

    The pose variables of ``graph`` and ``lsq`` sit at :attr:`pose_t`: the ground-truth stamps
    and the knots, in time order; :attr:`prior` says which of them carry a ground-truth prior.
    """

    name: str
    gt_t: Array
    gt_pose: Array
    enc_t: Array
    enc_phi: Array
    ticks_per_rev: float
    fixes: bool = False
    nominal_forward: Array | None = None
    gyro: GyroData | None = None
    knot_t: Array = field(default_factory=lambda: np.zeros(0))
    knot_pose: Array = field(default_factory=lambda: np.zeros((0, 3)))

    @cached_property
    def _pose_order(self) -> IntArray:
        return np.argsort(np.concatenate([self.gt_t, self.knot_t]), kind="stable")

    @property
    def pose_t(self) -> Array:
        """Stamps of the pose variables: ground truth and knots in time order, shape (M',)."""
        if not self.knot_t.size:
            return self.gt_t
        return np.concatenate([self.gt_t, self.knot_t])[self._pose_order]

    @property
    def n_poses(self) -> int:
        """Number of pose variables (ground-truth stamps plus knots)."""
        return self.gt_t.size + self.knot_t.size

    @cached_property
    def stamp_basis(self) -> Array:
        """How a timing error of each wheel's reading moves each ground-truth pose, (M', 3, n).

        A wheel read ``d_i`` s off a ground-truth stamp is off by ``omega_i d_i`` in angle
        (``omega_i`` its rate there, rad/s, from the encoders); the pose variables absorb such
        an error as an offset of the pose, ``R(theta) F diag(omega) d`` (world frame, ``F``
        the nominal forward matrix), the way they absorb the count errors
        (:attr:`calib.estimate.noise.NoiseModel.stamp_jitter_s`). Zero for pose fixes (the
        robot stands still at a fix), at knots, and without :attr:`nominal_forward`.
        """
        n = self.enc_phi.shape[1]
        out = np.zeros((self.n_poses, 3, n))
        if self.fixes or self.nominal_forward is None or self.enc_t.size < 2:
            return out
        rate = np.gradient(self.enc_phi, self.enc_t, axis=0)
        omega = np.stack([np.interp(self.gt_t, self.enc_t, rate[:, j]) for j in range(n)],
                         axis=1)  # (M, n)
        c, s = np.cos(self.gt_pose[:, 2]), np.sin(self.gt_pose[:, 2])
        rot = np.zeros((self.gt_t.size, 3, 3))
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = c, -s, s, c
        rot[:, 2, 2] = 1.0
        basis = rot @ self.nominal_forward[None] * omega[:, None, :]
        if not self.knot_t.size:
            return np.asarray(basis, dtype=np.float64)
        out[np.flatnonzero(self.prior)] = basis
        return out

    @property
    def prior(self) -> Array:
        """Which pose variables carry a ground-truth prior, bool, shape (M',)."""
        if not self.knot_t.size:
            return np.ones(self.gt_t.size, bool)
        return np.concatenate([np.ones(self.gt_t.size, bool),
                               np.zeros(self.knot_t.size, bool)])[self._pose_order]

    @property
    def pose_guess(self) -> Array:
        """Ground-truth poses at the ground-truth stamps, start values at the knots, (M', 3)."""
        if not self.knot_t.size:
            return self.gt_pose
        return np.concatenate([self.gt_pose, self.knot_pose])[self._pose_order]

    def with_gyro(self, gyro: GyroData, step_s: float) -> RunData:
        """The run with its gyro and knots about ``step_s`` apart between consecutive fixes.

        Any knots the run had are replaced (built afresh from its fixes). Spans between two
        ground-truth stamps that the gyro does not cover get no knots (and no gyro term). Knot
        poses start at the nominal dead reckoning, forward from the fix before and back from
        the fix after, blended linearly in time.

        Raises
        ------
        EstimationError
            Without :attr:`nominal_forward`, or for a step that is not positive.
        """
        if not (np.isfinite(step_s) and step_s > 0):
            raise EstimationError(f"the gyro knot step must be a positive time, got {step_s!r}")
        ta, tb = self.gt_t[:-1], self.gt_t[1:]
        cover = gyro.covers(ta, tb, dropouts=False)  # the windows skip the dropouts
        knots, owner = [], []
        for i in np.flatnonzero(cover):
            n = max(1, round(float(tb[i] - ta[i]) / step_s))
            knots.append(ta[i] + (tb[i] - ta[i]) * np.arange(1, n) / n)
            owner.append(np.full(n - 1, i))
        knot_t = np.concatenate(knots) if knots else np.zeros(0)
        owner_i = np.concatenate(owner).astype(int) if owner else np.zeros(0, int)
        if not knot_t.size:
            return replace(self, gyro=gyro, knot_t=np.zeros(0), knot_pose=np.zeros((0, 3)))
        reckon = self.nominal_poses(np.concatenate([self.gt_t, knot_t]))
        at_fix, at_knot = reckon[: self.gt_t.size], reckon[self.gt_t.size:]
        # Dead-reckoned forward from the fix before and back from the fix after, blended
        # linearly in time: the nominal robot's misclosure spread over the span.
        ends = []
        for j in (owner_i, owner_i + 1):
            pose = se2.compose(self.gt_pose[j], se2.between(at_fix[j], at_knot))
            pose[:, 2] = self.gt_pose[j, 2] + (at_knot[:, 2] - at_fix[j, 2])
            ends.append(pose)
        # The fixes' headings are known modulo a turn: the backward heading is taken within
        # half a turn of the forward one.
        ends[1][:, 2] = ends[0][:, 2] + se2.wrap_angle(ends[1][:, 2] - ends[0][:, 2])
        share = ((knot_t - self.gt_t[owner_i])
                 / (self.gt_t[owner_i + 1] - self.gt_t[owner_i]))[:, None]
        knot_pose = (1.0 - share) * ends[0] + share * ends[1]
        return replace(self, gyro=gyro, knot_t=knot_t, knot_pose=knot_pose)

    def nominal_poses(self, t: Array) -> Array:
        """Nominal dead reckoning from the first ground-truth pose at stamps ``t``, (K, 3).

        Exact SE(2) arcs of :attr:`nominal_forward` over the encoder increments, heading
        continuous; ``t`` inside the ground-truth span, any order.

        Raises
        ------
        EstimationError
            Without :attr:`nominal_forward`.
        """
        if self.nominal_forward is None:
            raise EstimationError(f"run {self.name!r}: no nominal robot to dead-reckon with")
        t = np.asarray(t, dtype=float)
        lo, hi = float(self.gt_t[0]), float(self.gt_t[-1])
        inner = self.enc_t[(self.enc_t > lo) & (self.enc_t < hi)]
        knots = np.unique(np.concatenate([[lo, hi], inner, np.clip(t, lo, hi)]))
        phi = np.stack([np.interp(knots, self.enc_t, self.enc_phi[:, j])
                        for j in range(self.enc_phi.shape[1])], axis=1)
        inc = np.diff(phi, axis=0) @ self.nominal_forward.T
        poses = se2.integrate(self.gt_pose[0], inc)
        poses[:, 2] = self.gt_pose[0, 2] + np.concatenate([[0.0], np.cumsum(inc[:, 2])])
        return poses[np.searchsorted(knots, np.clip(t, lo, hi))]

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

        :meth:`nominal_poses` at equally spaced stamps from the first to the last ground-truth
        stamp.

        Returns
        -------
        ndarray, shape (K, 3)
            Poses ``(x, y, theta)`` in m, m, rad (K >= 2).

        Raises
        ------
        EstimationError
            Without :attr:`nominal_forward`.
        """
        lo, hi = float(self.gt_t[0]), float(self.gt_t[-1])
        n_steps = max(1, round((hi - lo) / step_s))
        return self.nominal_poses(np.linspace(lo, hi, n_steps + 1))

    @property
    def n_windows(self) -> int:
        """Number of intervals between consecutive pose variables (:attr:`pose_t`)."""
        return self.n_poses - 1

    @cached_property
    def _grids(self) -> dict[float, Grid]:
        """The last grids built, by clock offset (:meth:`grid`)."""
        return {}

    def grid(self, delta: float = 0.0) -> Grid:
        """Increments on the union of the pose stamps and the (shifted) encoder stamps.

        The pose stamps are :attr:`pose_t` (the mocap stamps, plus the knots with a gyro);
        ``win`` indexes the interval between consecutive pose stamps. A few grids are kept
        by offset (a fit without a clock offset asks for the same one at every
        linearisation); treat the arrays as read-only.
        """
        grids = self._grids
        key = float(delta)
        if key not in grids:
            if len(grids) >= 4:
                grids.clear()
            grids[key] = self._grid(key)
        return grids[key]

    def _grid(self, delta: float) -> Grid:
        pose_t = self.pose_t
        te = self.enc_t - delta
        inside = (te > pose_t[0]) & (te < pose_t[-1])
        t_all = np.concatenate([pose_t, te[inside]])
        is_gt = np.concatenate([np.ones(pose_t.size, bool), np.zeros(int(inside.sum()), bool)])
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
        win = np.searchsorted(pose_t, t_all[:-1], side="right") - 1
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
    gyro: tuple[bool, ...] = ()
    if options.gyro:
        data, gyro = _with_gyros(runs, data, options)
    layout = Layout(
        kinematics.ParamModel.named(options.model, robot.n_wheels),
        options.marker_offset,
        len(data) if options.clock_offset else 0,
        gyro,
    )
    return data, layout


#: Memory of one gyro knot in a fit (its pose variable, the gyro and odometry factors on each
#: side, and their share of the solver's matrices), bytes: an upper estimate.
BYTES_PER_KNOT = 16 * 1024


def _with_gyros(runs: Sequence[RunLog], data: list[RunData], options: EstimationOptions,
                ) -> tuple[list[RunData], tuple[bool, ...]]:
    """The prepared runs with their gyros (:meth:`RunData.with_gyro`), and which have one."""
    mocap = [r.name for r, d in zip(runs, data, strict=True) if not d.fixes]
    if mocap:
        raise EstimationError(
            f"the gyro is used with pose fixes only (run {mocap[0]!r} has motion capture, "
            "which measures the heading already): declare the ground truth as fixes or drop "
            "the gyro")
    knots = sum(float(d.gt_t[-1] - d.gt_t[0]) for d in data if d.gt_t.size >= 2)
    knots /= options.gyro_step_s
    check_memory(knots * BYTES_PER_KNOT, f"the gyro's pose variables every "
                 f"{options.gyro_step_s:g} s ({knots:.3g} of them)")
    out, used = [], []
    for r, d in zip(runs, data, strict=True):
        g = None
        if r.gyro_t.size >= 2:
            g = GyroData.from_samples(r.gyro_t, r.gyro_z, options.noise.gyro_sigma_radps)
        with_gyro = None
        if g is not None and np.any(g.covers(d.gt_t[:-1], d.gt_t[1:], dropouts=False)):
            with_gyro = d.with_gyro(g, options.gyro_step_s)
            pose_t = with_gyro.pose_t
            if not np.any(g.covers(pose_t[:-1], pose_t[1:])):
                with_gyro = None  # dropouts over every window: its bias would be a gauge
        out.append(d if with_gyro is None else with_gyro)
        used.append(with_gyro is not None)
    if not any(used):
        raise EstimationError("the gyro was asked for, but no run has gyro samples spanning "
                              "two of its pose fixes")
    check_gyro_turn([d for d, u in zip(out, used, strict=True) if u])
    return out, tuple(used)


def check_gyro_turn(runs: Sequence[RunData]) -> None:
    """Refuse a gyro that turns the other way than the wheels, or by far more or less.

    Over every window of the runs the gyro covers: the gyro's heading change against the
    nominal robot's dead-reckoned one, judged by :func:`calib.gyro_check.gyro_turn_problem`
    (upside down, degrees per second, reading nothing, or beyond its factor either way: not the
    small scale error the estimators take in).

    Raises
    ------
    EstimationError
        Naming the likely mistake.
    """
    g_all, w_all = [], []
    for r in runs:
        if r.gyro is None or r.nominal_forward is None:
            continue
        t = r.pose_t
        ok = r.gyro.covers(t[:-1], t[1:])
        if not ok.any():
            continue
        heading = r.nominal_poses(t)[:, 2]
        g_all.append(r.gyro.integral(t[:-1][ok], t[1:][ok]))
        w_all.append(np.diff(heading)[ok])
    if not g_all:
        return
    problem = gyro_turn_problem(np.concatenate(g_all), np.concatenate(w_all))
    if problem is not None:
        raise EstimationError(problem)


def window_group(run: RunData, window_s: float) -> int:
    """Mocap intervals per window of about ``window_s`` seconds (at least one)."""
    period = float(np.median(np.diff(run.gt_t)))
    return max(1, round(window_s / period))

