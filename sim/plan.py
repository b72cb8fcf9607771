"""Calibration motion planning: motions that minimise the Cramer-Rao bound (``omnical plan``).

Two references, two kinds of plan:

- **mocap** (ground truth at every mocap stamp): one excitation. It is a waypoint list (the
  simulator's ``x y v omega`` rows, :func:`sim.trajectories.waypoints`): chords of the capture
  volume (a disc of radius ``max_extent_m`` round the start) from vertex to vertex on its edge,
  following a cyclic *pattern* of steps round the edge and turns while driving
  (:func:`pattern_waypoints`), each chord at the highest speed the wheel-speed limit allows over
  its heading sweep, with speed ramps at the acceleration limit. The search starts from the
  inscribed triangle, whose chords drive across each wheel of a 120-degree robot (the wheel
  being measured stands still, so its skew is seen against the slip of the other two), with a
  chord that turns about twice round for the arm (:data:`_MOCAP_STARTS`). The pattern is
  optimised by Nelder-Mead to minimise the mean log standard deviation of the Cramer-Rao bound
  over the calibration parameters (the log of their geometric mean, which does not depend on
  their units).
- **fixes** (ground truth only at the start and the end of each run, measured by hand on floor
  marks): a set of open runs from a mark, each a straight line in some body direction,
  optionally turning while it drives (the body sees the direction of travel sweep round: an arc
  in the body frame), ending where its end mark can be measured. The direction and turn of every
  run are optimised for the same criterion on the bound of start and end poses only.

The bound is that of the factor graph at the nominal robot, from noise-free logs of the planned
motion (:func:`noise_free_run`): :func:`calib.estimate.cramer_rao_bound`, for fixes on the runs
declared as pose fixes (:func:`fixes_bound`), as ``calibrate`` fits them.

A fixes plan may assume a yaw-rate gyro (:attr:`PlanNoise.gyro_sigma_radps`; ``calibrate
--reference fixes --gyro``): its runs are then optimised for the bound with the gyro, whose scale
error and per-run biases are estimated too. Those nuisance entries never enter the objective
or a predicted std: both use the model parameters' block of the bound (:func:`model_block`).
To show what the gyro buys, the plan is compared with the plan optimised without it (same
budget and seed; what ``omnical plan`` without ``--gyro`` gives) and with its own runs bounded
without the gyro (:func:`gyro_comparison`). The two differ a lot: with the gyro the optimiser
turns every run as fast as it may, which without the gyro bounds the skews about 3x worse
than the plan made for no gyro, while against that plan the gyro's gain is some 5 % on the
skews, 17 % on the arm and none on the radius (8 runs, 4 m, 300 bounds, 2 mm / 0.5 deg fixes,
0.002 rad/s at 200 Hz). A bound with the gyro costs about 1.6x one without (44 ms against 27
ms for those 8 runs); the knot spacing hardly matters (0.1 to 1 s: within 1 %).

Limits (:class:`PlanLimits`): the peak wheel speed ``max_i |w_i|`` (rad/s, nominal wheel matrix)
and the acceleration, taken as the larger of the world linear acceleration of the centre and the
tangential rim acceleration ``L |d omega / dt|`` of the rotation (m/s^2). For OMR IV they come from
the drive train (:func:`robot_limits`: the gear's 8000 rpm input speed over its 14:1 ratio, and
the acceleration the motors' continuous torque allows in the worst direction, from the power
study :func:`sim.power.max_admissible_accel`).

Every random choice takes a ``numpy.random.Generator``. Functions here are pure (no files); the
command line is :mod:`sim.cli.plan`.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize

from calib import kinematics
from calib._typing import Array
from calib.budget import check_count, check_memory
from calib.errors import EstimateUnreliable, InputError
from calib.estimate import EstimationOptions, NoiseModel, cramer_rao_bound
from calib.estimate.identifiability import natural_scale
from calib.estimate.problem import Layout, as_fixes
from calib.robot import Robot
from calib.runlog import RunLog
from sim.dynamic import DynamicParams
from sim.kinematic import SlipSettings
from sim.motor import RPM
from sim.power import max_admissible_accel
from sim.sensors import (
    EncoderSettings,
    GyroSettings,
    MocapSettings,
    SensorSettings,
    simulate_run,
)
from sim.trajectories import Trajectory, exciting, waypoints

#: Ground-truth references ``omnical plan --reference`` accepts.
REFERENCES = ("mocap", "fixes")

#: Default extent (m) of the motion round its start: a capture volume, a floor.
DEFAULT_EXTENT_M = {"mocap": 1.5, "fixes": 4.0}

#: Report units of the shared model's parameters: name -> (unit suffix, factor from rad / m).
_UNITS = {"skew": ("deg", math.degrees(1.0)), "radius": ("m", 1.0), "arm": ("m", 1.0)}


# --------------------------------------------------------------------------- ranges
#: Sane range ``(least, most)`` of every size and noise level a plan takes, in the units of its
#: field (the flags of ``omnical plan`` use the same): beyond them a plan either cannot be
#: computed (a relative slip of 1e6 makes the bound singular) or would take the machine's
#: memory and hours (a 1e9 s motion, a million runs) before it says anything useful.
PLAN_RANGES: dict[str, tuple[float, float]] = {
    "max_wheel_speed_radps": (1e-2, 1e4),
    "max_accel_mps2": (1e-3, 1e3),
    "max_extent_m": (0.1, 100.0),
    "slip_sigma": (0.0, 1.0),
    "wheel_walk": (0.0, 10.0),
    "mocap_sigma_pos_m": (1e-7, 1.0),
    "mocap_sigma_yaw_deg": (1e-6, 90.0),
    "fix_sigma_pos_m": (1e-7, 1.0),
    "fix_sigma_yaw_deg": (1e-6, 90.0),
    "encoder_rate_hz": (1.0, 10_000.0),
    "mocap_rate_hz": (1.0, 10_000.0),
    "gyro_rate_hz": (1.0, 10_000.0),
    "gyro_sigma_radps": (1e-7, 10.0),
    "duration_s": (1.0, 3600.0),
    "max_duration_s": (1.0, 86_400.0),
}
#: Most runs of a fixes plan, and bounds the optimiser may compute.
MAX_RUNS = 64
MAX_EVALS = 10_000


def check_range(key: str, value: float, name: str | None = None, scale: float = 1.0) -> None:
    """Refuse a plan setting outside :data:`PLAN_RANGES` (or not a finite number).

    Parameters
    ----------
    key : str
        A key of :data:`PLAN_RANGES`.
    value : float
        In the field's unit.
    name : str, optional
        How the message names it (default ``key``; the command line passes its flag).
    scale : float
        The message's unit in the field's (1000 for a flag in mm of a field in m).

    Raises
    ------
    InputError
    """
    lo, hi = PLAN_RANGES[key]
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(
        value) and lo <= value <= hi
    if not ok:
        shown = f"{value * scale:g}" if isinstance(value, (int, float)) else repr(value)
        raise InputError(f"{name or key} must be between {lo * scale:g} and {hi * scale:g}, "
                         f"got {shown}")


#: Memory of a bound, per second of planned motion (measured: a 60 s mocap plan peaks at
#: 290 MB with the interpreter, numpy, scipy and gtsam; rounded up): per ground-truth sample
#: (mocap), per encoder and gyro sample, and the 200 Hz noise-free integration.
BYTES_PER_MOCAP_SAMPLE = 4096
BYTES_PER_SENSOR_SAMPLE = 1024
BYTES_PER_PLANNED_S = 16 * 1024


def plan_memory(reference: str, motion_s: float, noise: PlanNoise) -> float:
    """Bytes the bounds of ``motion_s`` seconds of planned motion need (all runs together)."""
    check_reference(reference)
    per_s = noise.encoder_rate_hz * BYTES_PER_SENSOR_SAMPLE + BYTES_PER_PLANNED_S
    if reference == "mocap":
        per_s += noise.mocap_rate_hz * BYTES_PER_MOCAP_SAMPLE
    if noise.gyro:
        per_s += noise.gyro_rate_hz * BYTES_PER_SENSOR_SAMPLE
    return float(motion_s) * per_s


def check_plan_size(reference: str, duration_s: float, noise: PlanNoise, *, n_runs: int = 1,
                    max_evals: int = 300, max_duration_s: float | None = None) -> None:
    """Refuse a plan too large to compute, before any of it starts.

    Parameters
    ----------
    reference : {"mocap", "fixes"}
    duration_s : float
        Mocap: the excitation; fixes: the longest run, s (within :data:`PLAN_RANGES`).
    noise : PlanNoise
        Its rates set the samples per second.
    n_runs : int
        Fixes: the runs (at most :data:`MAX_RUNS`).
    max_evals : int
        Bounds the optimiser may compute (at most :data:`MAX_EVALS`).
    max_duration_s : float, optional
        With a target: the longest total motion it may lengthen the plan to.

    Raises
    ------
    InputError
        A size out of range, or bounds that need more memory than this machine has.
    """
    check_range("duration_s", duration_s, "the duration (s)")
    check_count(max_evals, MAX_EVALS, "the bounds the optimiser may compute")
    runs = 1 if reference == "mocap" else int(n_runs)
    check_count(runs, MAX_RUNS, "the number of runs")
    motion = duration_s * runs
    if max_duration_s is not None:
        check_range("max_duration_s", max_duration_s, "the longest plan for the target (s)")
        motion = max(motion, max_duration_s)
    check_memory(plan_memory(reference, motion, noise), f"a bound of {motion:g} s of motion")


# --------------------------------------------------------------------------- limits
@dataclass(frozen=True)
class PlanLimits:
    """What the planned motion may ask of the robot.

    Attributes
    ----------
    max_wheel_speed_radps : float
        Peak wheel angular rate, rad/s.
    max_accel_mps2 : float
        Peak acceleration, m/s^2: the larger of the centre's world linear acceleration and the
        rim acceleration ``L |d omega/dt|`` of the rotation.
    max_extent_m : float
        Largest distance from the start, m (capture volume or floor).
    source : str
        Where the speed and acceleration limits come from, for reports.
    """

    max_wheel_speed_radps: float
    max_accel_mps2: float
    max_extent_m: float
    source: str = "given"

    def __post_init__(self) -> None:
        for key in ("max_wheel_speed_radps", "max_accel_mps2", "max_extent_m"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"limit {key} must be positive and finite, got {v!r}")
            check_range(key, v, f"limit {key}")


def omr4_drive_limits(robot: Robot, params: DynamicParams | None = None) -> tuple[float, float]:
    """Wheel-speed and acceleration limits of OMR IV's drive train.

    Parameters
    ----------
    robot : Robot
        Geometry for the power study.
    params : DynamicParams, optional
        Defaults to :meth:`sim.dynamic.DynamicParams.omr4` (RE 30 motor, GP 32 C 14:1 gear).

    Returns
    -------
    max_wheel_speed_radps : float
        Gear max. input speed over the gear ratio (8000 rpm / 14 = 59.8 rad/s).
    max_accel_mps2 : float
        Largest acceleration from rest that the continuous torque and power ratings allow in
        every direction of travel (the power study's worst direction), m/s^2.
    """
    params = DynamicParams.omr4() if params is None else params
    w_max = params.gear.max_input_speed_rpm / params.gear.ratio * RPM
    a_dir = max_admissible_accel(robot, params, 0.0, np.arange(0.0, 360.0, 5.0))
    return float(w_max), float(np.min(a_dir))


def robot_limits(robot: Robot, max_wheel_speed_radps: float | None = None,
                 max_accel_mps2: float | None = None, max_extent_m: float = 1.5) -> PlanLimits:
    """The limits for ``robot``: flags where given, else the robot's drive train.

    Only OMR IV (robot name ``omr4``) has a drive-train model (:func:`omr4_drive_limits`); any
    other robot needs both limits given.

    Raises
    ------
    InputError
        If a limit is not positive, or missing for a robot without a drive-train model.
    """
    for v, flag, key in ((max_wheel_speed_radps, "--max-wheel-speed", "max_wheel_speed_radps"),
                         (max_accel_mps2, "--max-accel", "max_accel_mps2"),
                         (max_extent_m, "--max-extent", "max_extent_m")):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(f"{flag} must be positive, got {v!r}")
        if v is not None:
            check_range(key, v, flag)
    given = [v for v in (max_wheel_speed_radps, max_accel_mps2) if v is not None]
    if len(given) == 2:
        assert max_wheel_speed_radps is not None and max_accel_mps2 is not None
        return PlanLimits(float(max_wheel_speed_radps), float(max_accel_mps2), max_extent_m,
                          "given")
    if robot.name != "omr4":
        raise InputError(f"robot {robot.name!r} has no drive-train model: give both "
                         "--max-wheel-speed and --max-accel")
    w_max, a_max = omr4_drive_limits(robot)
    src = "OMR IV drive train (gear input speed / ratio; continuous torque, power study)"
    if given:
        src += " and flags"
    return PlanLimits(w_max if max_wheel_speed_radps is None else float(max_wheel_speed_radps),
                      a_max if max_accel_mps2 is None else float(max_accel_mps2),
                      max_extent_m, src)


@dataclass(frozen=True)
class MotionPeaks:
    """Peak demands of a motion (see :class:`PlanLimits` for the definitions).

    Attributes
    ----------
    wheel_speed_radps : float
    accel_mps2 : float
    linear_accel_mps2, rim_accel_mps2 : float
        The two parts of ``accel_mps2``.
    extent_m : float
        Largest distance from the start, m.
    path_length_m : float
    """

    wheel_speed_radps: float
    accel_mps2: float
    linear_accel_mps2: float
    rim_accel_mps2: float
    extent_m: float
    path_length_m: float

    def within(self, limits: PlanLimits, rtol: float = 1e-6) -> bool:
        """Whether every peak is at or below its limit (relative tolerance ``rtol``)."""
        k = 1.0 + rtol
        return (self.wheel_speed_radps <= limits.max_wheel_speed_radps * k
                and self.accel_mps2 <= limits.max_accel_mps2 * k
                and self.extent_m <= limits.max_extent_m * k)


def motion_peaks(trajectory: Trajectory, robot: Robot, rate_hz: float = 1000.0) -> MotionPeaks:
    """Peak wheel speed, acceleration and extent of a motion driven exactly.

    Parameters
    ----------
    trajectory : Trajectory
    robot : Robot
        Its wheel matrix turns body twists into wheel rates; its largest arm scales the rim
        acceleration.
    rate_hz : float
        Sampling rate of the check, Hz (accelerations by central differences).

    Returns
    -------
    MotionPeaks
    """
    t, pose = trajectory.reference_path(rate_hz)
    tw = trajectory.twist(t)
    w = tw @ robot.wheel_matrix().T
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    vw = np.stack([c * tw[:, 0] - s * tw[:, 1], s * tw[:, 0] + c * tw[:, 1]], axis=1)
    acc = np.gradient(vw, t, axis=0)
    alpha = np.gradient(tw[:, 2], t)
    lin = float(np.max(np.hypot(acc[:, 0], acc[:, 1])))
    rim = float(np.max(robot.arm) * np.max(np.abs(alpha)))
    return MotionPeaks(float(np.max(np.abs(w))), max(lin, rim), lin, rim,
                       float(np.max(np.hypot(pose[:, 0], pose[:, 1]))),
                       float(np.sum(np.hypot(*np.diff(pose[:, :2], axis=0).T))))


def limits_of(trajectory: Trajectory, robot: Robot) -> PlanLimits:
    """The peaks of a motion as limits: to plan within what another motion asks of the robot."""
    pk = motion_peaks(trajectory, robot)
    return PlanLimits(pk.wheel_speed_radps, pk.accel_mps2, pk.extent_m,
                      f"peaks of the {trajectory.name} motion")


# --------------------------------------------------------------------------- noise
@dataclass(frozen=True)
class PlanNoise:
    """The scenario the bound is computed for (standard deviations).

    Attributes
    ----------
    slip_sigma : float
        Relative white wheel slip per 1 ms (the estimator's noise model).
    mocap_sigma_pos_m, mocap_sigma_yaw_deg : float
        Mocap noise per sample (reference ``mocap``).
    fix_sigma_pos_m, fix_sigma_yaw_deg : float
        Noise of a hand-measured pose fix (reference ``fixes``).
    encoder_rate_hz, mocap_rate_hz : float
        Sample rates of the logs.
    gyro_sigma_radps : float or None
        White noise of a yaw-rate gyro sample, rad/s; None: no gyro. A gyro goes with the
        reference ``fixes`` only (it ties the heading between the fixes, as ``omnical
        calibrate --reference fixes --gyro`` uses it); its scale error, delay and a bias per run are
        estimated with the calibration, so the bound carries them as nuisance parameters.
    gyro_rate_hz : float
        Sample rate of the gyro, Hz (used only with ``gyro_sigma_radps``).
    wheel_walk : float
        Additive wheel-angle random walk, rad/sqrt(s) (the estimator's noise model; 0: none).

    Raises
    ------
    InputError
        For a noise or rate that is not positive and finite (slip: not >= 0).
    """

    slip_sigma: float = 0.01
    mocap_sigma_pos_m: float = 0.5e-3
    mocap_sigma_yaw_deg: float = 0.1
    fix_sigma_pos_m: float = 2e-3
    fix_sigma_yaw_deg: float = 0.5
    encoder_rate_hz: float = 100.0
    mocap_rate_hz: float = 100.0
    gyro_sigma_radps: float | None = None
    gyro_rate_hz: float = 200.0
    wheel_walk: float = 0.0

    def __post_init__(self) -> None:
        keys = ["mocap_sigma_pos_m", "mocap_sigma_yaw_deg", "fix_sigma_pos_m",
                "fix_sigma_yaw_deg", "encoder_rate_hz", "mocap_rate_hz", "gyro_rate_hz"]
        if self.gyro_sigma_radps is not None:
            keys.append("gyro_sigma_radps")
        for key in keys:
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"{key} must be positive and finite, got {v!r}")
            check_range(key, v)
        for key in ("slip_sigma", "wheel_walk"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"{key} must be >= 0, got {v!r}")
            check_range(key, v)

    @property
    def gyro(self) -> bool:
        """Whether the scenario has a yaw-rate gyro."""
        return self.gyro_sigma_radps is not None

    def without_gyro(self) -> PlanNoise:
        """The same scenario without the gyro."""
        return replace(self, gyro_sigma_radps=None)

    def options(self, reference: str) -> EstimationOptions:
        """Estimation options of the shared model for ``reference``.

        The estimator has one ground-truth noise for all poses, so for fixes its mocap fields
        carry the fix noise. With a gyro (fixes only) the options use it
        (``EstimationOptions.gyro``, knots at its default ``gyro_step_s``) at this noise.

        Raises
        ------
        InputError
            For an unknown reference, or a gyro with the reference ``mocap``.
        """
        check_reference(reference)
        check_gyro(reference, self)
        if reference == "mocap":
            nm = NoiseModel(self.mocap_sigma_pos_m, self.mocap_sigma_yaw_deg, self.slip_sigma,
                            wheel_walk=self.wheel_walk)
            return EstimationOptions(model="shared", noise=nm)
        nm = NoiseModel(self.fix_sigma_pos_m, self.fix_sigma_yaw_deg, self.slip_sigma,
                        wheel_walk=self.wheel_walk)
        if self.gyro_sigma_radps is None:
            return EstimationOptions(model="shared", noise=nm)
        return EstimationOptions(model="shared", gyro=True,
                                 noise=replace(nm, gyro_sigma_radps=self.gyro_sigma_radps))

    def sensors(self, reference: str, noisy: bool) -> SensorSettings:
        """Simulator sensor settings (noise-free for the bound, else at this noise).

        With a gyro it is sampled at ``gyro_rate_hz``, without bias (noise-free: no white
        noise either).
        """
        check_reference(reference)
        pos, yaw = ((self.mocap_sigma_pos_m, self.mocap_sigma_yaw_deg) if reference == "mocap"
                    else (self.fix_sigma_pos_m, self.fix_sigma_yaw_deg))
        if not noisy:
            pos, yaw = 0.0, 0.0
        gyro = None
        if self.gyro_sigma_radps is not None:
            gyro = GyroSettings(rate_hz=self.gyro_rate_hz,
                                sigma_radps=self.gyro_sigma_radps if noisy else 0.0,
                                bias_radps=0.0)
        return SensorSettings(encoder=EncoderSettings(rate_hz=self.encoder_rate_hz),
                              mocap=MocapSettings(rate_hz=self.mocap_rate_hz, sigma_pos_m=pos,
                                                  sigma_yaw_deg=yaw), gyro=gyro)


def check_gyro(reference: str, noise: PlanNoise) -> None:
    """Raise :class:`InputError` if ``noise`` has a gyro and ``reference`` is not ``fixes``."""
    if noise.gyro and reference != "fixes":
        raise InputError("--gyro is used between pose fixes (--reference fixes): motion "
                         "capture measures the heading already")


def check_reference(reference: str) -> None:
    """Raise :class:`InputError` unless ``reference`` is one of :data:`REFERENCES`."""
    if reference not in REFERENCES:
        raise InputError(f"unknown reference {reference!r}: expected one of "
                         f"{', '.join(REFERENCES)}")


# --------------------------------------------------------------------------- segments
def _profile_time(length: Array, speed: Array, accel: float) -> Array:
    """Duration (s) of a trapezoidal (or triangular) segment from rest to rest."""
    peak = np.minimum(speed, np.sqrt(length * accel))
    return 2.0 * peak / accel + (length - peak**2 / accel) / peak


def _length_for_time(t: float, speed: float, accel: float) -> float:
    """Longest segment (m) that :func:`_profile_time` drives in ``t`` seconds."""
    if t <= 2.0 * speed / accel:
        return accel * (t / 2.0) ** 2
    return speed * (t - speed / accel)


def segment_speed(robot: Robot, body_dir_rad: float, turn_per_m: float, length_m: float,
                  max_wheel_speed_radps: float) -> float:
    """Highest cruise speed (m/s) of a segment whose peak wheel rate stays within the limit.

    During the segment the body sees the world direction of travel turn from ``body_dir_rad``
    by ``-turn_per_m * length_m``. Wheel ``i`` turns at ``v (A_i cos(a - phi_i) + s_i k)`` for
    the body direction ``a`` (``A_i, phi_i`` from the first two columns of the wheel matrix,
    ``s_i`` its third): the peak over the sweep is at its ends or where ``a = phi_i`` or
    ``phi_i + pi`` inside it, so it is exact.
    """
    w = robot.wheel_matrix()
    sweep = -turn_per_m * length_m
    lo, hi = sorted((body_dir_rad, body_dir_rad + sweep))
    amp = np.hypot(w[:, 0], w[:, 1])
    phase = np.arctan2(w[:, 1], w[:, 0])
    cands = [np.array([lo, hi])]
    for extra in (0.0, np.pi):
        c = phase + extra
        first = c + 2 * np.pi * np.ceil((lo - c) / (2 * np.pi))  # first copy at or above lo
        for m in range(math.ceil((hi - lo) / (2 * np.pi)) + 1):
            cands.append(first + 2 * np.pi * m)
    a = np.concatenate(cands)
    a = a[(a >= lo - 1e-12) & (a <= hi + 1e-12)]
    rate = np.abs(amp[None, :] * np.cos(a[:, None] - phase[None, :]) + w[None, :, 2] * turn_per_m)
    return max_wheel_speed_radps / float(np.max(rate))


def max_turn_per_m(robot: Robot) -> float:
    """Largest turn rate per metre (rad/m) whose rim acceleration stays within the linear one."""
    return 1.0 / float(np.max(robot.arm))


@dataclass(frozen=True)
class PlannedRun:
    """One run of a plan.

    Attributes
    ----------
    name : str
    waypoints : ndarray, shape (K, 4)
        Rows ``[x, y, v, omega]`` (m, m, m/s, rad/s) in the frame of the start pose.
    accel_mps2 : float
        Speed-ramp acceleration the waypoints are driven with, m/s^2.
    trajectory : Trajectory
        ``waypoints(waypoints, accel_mps2)``.
    duration_s : float
        Length of the run (the trajectory, then standing still to this time), s.
    """

    name: str
    waypoints: Array
    accel_mps2: float
    trajectory: Trajectory = field(repr=False)
    duration_s: float

    @classmethod
    def make(cls, name: str, rows: ArrayLike, accel_mps2: float,
             duration_s: float | None = None) -> PlannedRun:
        """Build a run from waypoint rows (duration: the trajectory's, or longer if given)."""
        wp = np.asarray(rows, dtype=float)
        traj = waypoints(wp, accel_mps2, name=name)
        d = traj.duration_s if duration_s is None else max(float(duration_s), traj.duration_s)
        return cls(name, wp, float(accel_mps2), traj, d)

    def reference(self, rate_hz: float = 100.0) -> tuple[Array, Array]:
        """The body poses the robot should follow, sampled at ``rate_hz`` (from 1 kHz arcs).

        Returns
        -------
        t : ndarray, shape (M,)
            ``k / rate_hz`` up to the run's duration, s.
        pose : ndarray, shape (M, 3)
            ``(x, y, theta)`` in m, m, rad, heading unwrapped.
        """
        tf, pf = self.trajectory.reference_path(1000.0)
        t = np.arange(math.floor(self.duration_s * rate_hz + 1e-9) + 1) / rate_hz
        pose = np.stack([np.interp(t, tf, pf[:, j]) for j in range(3)], axis=1)
        return t, pose


def pattern_waypoints(robot: Robot, pattern: ArrayLike, duration_s: float,
                      limits: PlanLimits, rotation_rad: float = 0.0) -> tuple[Array, float]:
    """Waypoints that repeat a pattern of chords of the extent disc for a duration.

    The robot drives from the start (the disc's centre) to a first vertex on the disc's edge at
    angle ``rotation_rad``, then from vertex to vertex: segment ``j`` uses pattern row
    ``[step_rad, turn_rad] = pattern[j mod S]``, moving on by ``step_rad`` round the edge (a chord
    of length ``2 R sin(step_rad / 2)``) while turning by ``turn_rad`` (clipped to
    :func:`max_turn_per_m` per metre), at the fastest speed the wheel-speed limit allows over
    the segment's heading sweep. Its direction in the body frame follows from the chord and the
    heading. The inscribed triangle (three steps of 120 deg) drives across each wheel of a
    120-deg robot when ``rotation_rad`` is 0; whole turns keep that. The last segment is
    shortened to end at ``duration_s``.

    Parameters
    ----------
    robot : Robot
    pattern : array_like, shape (S, 2)
        Rows ``[step_rad, turn_rad]``.
    duration_s : float
        Length of the motion, s.
    limits : PlanLimits
        ``max_extent_m`` is the disc's radius (the vertices sit at 98 % of it).
    rotation_rad : float
        Angle of the first vertex, rad (world frame of the start).

    Returns
    -------
    rows : ndarray, shape (K, 4)
        Waypoints ``[x, y, v, omega]``, the first the start ``[0, 0, 0, 0]``.
    accel_mps2 : float
        The speed-ramp acceleration (the acceleration limit).
    """
    pat = np.asarray(pattern, dtype=float)
    if pat.ndim != 2 or pat.shape[1] != 2 or pat.shape[0] < 1 or not np.all(np.isfinite(pat)):
        raise InputError(f"a pattern must have shape (S, 2) of finite numbers, got {pat.shape}")
    d = _positive_duration(duration_s)
    accel = limits.max_accel_mps2
    radius = 0.98 * limits.max_extent_m
    k_max = max_turn_per_m(robot)
    pos, heading, t, angle = np.zeros(2), 0.0, 0.0, float(rotation_rad)
    rows = [[0.0, 0.0, 0.0, 0.0]]
    for j in range(100_000):
        if t >= d - 1e-6:
            break
        if j == 0:
            turn = 0.0
        else:
            step, turn = pat[(j - 1) % pat.shape[0]]
            angle += float(step)
        target = radius * np.array([math.cos(angle), math.sin(angle)])
        delta = target - pos
        length = float(np.hypot(delta[0], delta[1]))
        if length < 0.02 * radius:
            continue  # a step of (nearly) a whole turn: no chord
        k = float(np.clip(turn / length, -k_max, k_max))
        body_dir = math.atan2(delta[1], delta[0]) - heading
        v = segment_speed(robot, body_dir, k, length, limits.max_wheel_speed_radps)
        seg_t = float(_profile_time(np.array(length), np.array(v), accel))
        if t + seg_t > d:
            short = _length_for_time(d - t, v, accel)
            if short < 1e-3:
                break
            target = pos + delta * (short / length)
            length, seg_t = short, d - t
        rows.append([float(target[0]), float(target[1]), v, v * k])
        pos, heading, t = target, heading + k * length, t + seg_t
    if len(rows) < 2:
        raise InputError("the extent and duration leave no room for a motion")
    return np.array(rows), accel


def line_waypoints(robot: Robot, body_dir_rad: float, turn_frac: float, limits: PlanLimits,
                   max_run_s: float) -> tuple[Array, float]:
    """One open run from a mark: a straight line turning while it drives.

    Parameters
    ----------
    robot : Robot
    body_dir_rad : float
        Direction of travel in the body frame at the start (= world frame of the mark), rad.
    turn_frac : float
        Turn rate as a fraction of :func:`max_turn_per_m` (sign: CCW positive).
    limits : PlanLimits
        The line is ``max_extent_m`` long, or shorter to last at most ``max_run_s``.
    max_run_s : float
        Longest run, s.

    Returns
    -------
    rows : ndarray, shape (2, 4)
    accel_mps2 : float
    """
    k = float(np.clip(turn_frac, -1.0, 1.0)) * max_turn_per_m(robot)
    length = limits.max_extent_m
    v = segment_speed(robot, body_dir_rad, k, length, limits.max_wheel_speed_radps)
    accel = limits.max_accel_mps2
    if float(_profile_time(np.array(length), np.array(v), accel)) > max_run_s:
        length = _length_for_time(max_run_s, v, accel)
    end = length * np.array([math.cos(body_dir_rad), math.sin(body_dir_rad)])
    return np.array([[0.0, 0.0, 0.0, 0.0], [end[0], end[1], v, v * k]]), accel


def open_line_runs(robot: Robot, n: int = 8, max_extent_m: float = 4.0,
                   turn_frac: float = 0.8, max_run_s: float = 60.0) -> list[PlannedRun]:
    """A simple fixed layout of open fix runs: lines in ``n`` directions over a half turn.

    Every other line turns while it drives (``+turn_frac``, ``-turn_frac`` alternately, as a
    fraction of :func:`max_turn_per_m`); each starts and ends on a mark. The layout the tests
    and ``benchmarks/bench_fixes.py`` calibrate from start and end fixes (``omnical plan``
    searches its own).

    Parameters
    ----------
    robot : Robot
    n : int
        Number of runs.
    max_extent_m : float
        Floor size: the longest line, m.
    turn_frac : float
        Turn of the turning lines, a fraction of the most the wheels allow.
    max_run_s : float
        Longest run, s.

    Returns
    -------
    list of PlannedRun
        Named ``run_01`` ... .
    """
    lim = robot_limits(robot, max_extent_m=max_extent_m)
    runs = []
    for i in range(n):
        turn = 0.0 if i % 2 == 0 else (turn_frac if (i // 2) % 2 == 0 else -turn_frac)
        rows, acc = line_waypoints(robot, np.pi * i / n, turn, lim, max_run_s)
        runs.append(PlannedRun.make(f"run_{i + 1:02d}", rows, acc))
    return runs


# --------------------------------------------------------------------------- bounds
def noise_free_run(robot: Robot, run: PlannedRun, noise: PlanNoise, reference: str,
                   step_hz: float = 1000.0) -> tuple[RunLog, Array]:
    """The log a plan's run gives without noise (the bound's linearisation point).

    Parameters
    ----------
    robot : Robot
        Both the nominal and the true robot.
    run : PlannedRun
    noise : PlanNoise
        Rates of the sensors.
    reference : {"mocap", "fixes"}
        ``fixes`` keeps only the first and the last ground-truth pose.
    step_hz : float
        Integration rate of the simulator.

    Returns
    -------
    log : RunLog
    true_poses : ndarray, shape (M, 3)
        True base poses at the ground-truth stamps.
    """
    res = simulate_run(robot, robot, run.trajectory, run.duration_s, np.random.default_rng(0),
                       noise.sensors(reference, noisy=False), SlipSettings(), step_hz=step_hz,
                       name=run.name)
    log, poses = res.log, res.truth_pose
    if reference == "fixes":
        log, poses = ends_only(log), poses[[0, -1]]
    return log, poses


def ends_only(log: RunLog) -> RunLog:
    """The run with only its first and last ground-truth pose (start and end fixes)."""
    if log.gt_t.size < 2:
        raise InputError(f"run {log.name!r} needs at least two ground-truth poses")
    idx = [0, log.gt_t.size - 1]
    return replace(log, gt_t=log.gt_t[idx], gt_pose=log.gt_pose[idx])


def fixes_bound(logs: Sequence[RunLog], truth: Robot, options: EstimationOptions,
                true_poses: Sequence[Array]) -> tuple[Array, tuple[str, ...]]:
    """Cramer-Rao bound of a calibration on runs with start and end fixes only.

    :func:`calib.estimate.cramer_rao_bound` on the runs declared as pose fixes
    (:func:`calib.estimate.problem.as_fixes`): with two poses per run the graph has one odometry
    factor over the whole run (its noise propagated over every encoder increment) and two pose
    priors at the fix noise (``options.noise``'s mocap fields). With ``options.gyro`` (and
    gyro samples in the logs) it has pose variables at knots between the fixes, tied by the
    gyro's heading change, and the gyro's scale error and one bias per run after the model
    parameters.

    Returns
    -------
    covariance : ndarray, shape (P, P)
        Skews in rad, lengths in m.
    names : tuple of str

    Raises
    ------
    EstimateUnreliable
        If the graph back end finds the system singular (:func:`cramer_rao_bound` names it).
    """
    return cramer_rao_bound([as_fixes(lg) for lg in logs], truth, options, true_poses)


def plan_bound(robot: Robot, runs: Sequence[PlannedRun], noise: PlanNoise, reference: str,
               step_hz: float = 200.0, *, model_only: bool = True
               ) -> tuple[Array, tuple[str, ...]]:
    """Cramer-Rao bound (covariance, rad and m) of a plan's runs at the nominal robot.

    ``step_hz`` is the simulator's integration rate for the noise-free logs; without slip the
    motion is exact arcs of a smooth command, and 200 Hz gives the bound of 1 kHz to 1e-6.

    With a gyro (``noise.gyro_sigma_radps``, fixes only) the bound also has the gyro's scale
    error and a bias per run, which the calibration estimates as well: ``model_only`` (the
    default) returns the block of the model parameters (the bound with those nuisance
    parameters unknown, i.e. marginalised), else the full bound.

    Returns
    -------
    covariance : ndarray, shape (P, P)
        ``P`` = 5 model parameters (shared model), or with ``model_only=False`` those and the
        nuisance entries after them (:func:`calib.estimate.cramer_rao_bound`'s order).
    names : tuple of str
    """
    check_gyro(reference, noise)
    pairs = [noise_free_run(robot, r, noise, reference, step_hz) for r in runs]
    logs, poses = [p[0] for p in pairs], [p[1] for p in pairs]
    options = noise.options(reference)
    try:
        if reference == "mocap":
            cov, names = cramer_rao_bound(logs, robot, options, poses)
        else:
            cov, names = fixes_bound(logs, robot, options, poses)
    except np.linalg.LinAlgError as exc:
        raise EstimateUnreliable(f"the bound of these runs is singular ({exc}): this motion "
                                 "and noise cannot determine the calibration") from None
    return model_block(cov, names) if model_only else (cov, names)


#: A plan whose predicted std of a parameter exceeds this many natural units (0.01 rad of
#: skew, 1 % of radius or arm: :mod:`calib.estimate.identifiability`) cannot determine the
#: calibration. Looser than calibrate's one unit: a plan of two short runs (skews to about
#: 3 units) is still a plan to lengthen, while a degenerate one is off by 1000s of units.
MAX_NATURAL_STD = 10.0


def check_determined(plan: Plan) -> None:
    """Refuse a plan that cannot determine the calibration (exit code 1).

    Raises
    ------
    EstimateUnreliable
        If a parameter's predicted std exceeds :data:`MAX_NATURAL_STD` natural units, naming
        each such parameter with its std.
    """
    layout = Layout(kinematics.ParamModel.named("shared", plan.robot.n_wheels), False, 0, ())
    if tuple(layout.names) != tuple(plan.names):
        raise InputError(f"a plan of the shared model's parameters, got {plan.names}")
    scale = natural_scale(layout, plan.robot.params("shared"))
    std = plan.std
    bad = [(n, s, u) for n, s, u in zip(plan.names, std, scale, strict=True)
           if not (np.isfinite(s) and s <= MAX_NATURAL_STD * u)]
    if not bad:
        return
    report = plan.std_report()
    shown = ", ".join(f"{k} {v:.3g}" for k, v in report.items()
                      if k.rsplit("_", 1)[0] in {n for n, _, _ in bad})
    raise EstimateUnreliable(
        f"this {plan.reference} plan cannot determine the calibration: predicted std {shown} "
        f"(more than {MAX_NATURAL_STD:g} natural units: 0.01 rad of skew, 1 % of radius or "
        "arm); check --max-extent, the limits and the noise")


#: Name prefixes of the bound's entries that are not calibration parameters.
_NUISANCE_PREFIXES = ("marker_", "clock_", "gyro_")


def is_model_parameter(name: str) -> bool:
    """Whether a bound entry is a calibration parameter (not a gyro, clock or marker entry)."""
    return not name.startswith(_NUISANCE_PREFIXES)


def model_block(cov: Array, names: Sequence[str]) -> tuple[Array, tuple[str, ...]]:
    """The model parameters' block of a bound (their bound with the other entries unknown).

    Parameters
    ----------
    cov : ndarray, shape (P, P)
    names : sequence of str, length P

    Returns
    -------
    covariance : ndarray, shape (M, M)
        Rows and columns of the ``M`` model parameters (:func:`is_model_parameter`).
    names : tuple of str
    """
    idx = [i for i, n in enumerate(names) if is_model_parameter(n)]
    c = np.asarray(cov, dtype=float)
    return c[np.ix_(idx, idx)], tuple(names[i] for i in idx)


def gyro_comparison(robot: Robot, runs: Sequence[PlannedRun], noise: PlanNoise,
                    reference: str, step_hz: float = 200.0
                    ) -> tuple[Array, tuple[str, ...], dict[str, Any]]:
    """The bound of a plan's runs and, with a gyro, what the gyro buys.

    Parameters
    ----------
    robot : Robot
    runs : sequence of PlannedRun
    noise : PlanNoise
    reference : {"mocap", "fixes"}
    step_hz : float
        See :func:`plan_bound`.

    Returns
    -------
    covariance : ndarray, shape (5, 5)
        The bound of the model parameters (with the gyro if ``noise`` has one), rad and m.
    names : tuple of str
    gyro : dict
        Empty without a gyro; else ``std_same_runs`` (list, the same runs' bound without the
        gyro, rad and m, in ``names``' order: one more bound) and ``nuisance_std`` (name ->
        std of each of the gyro's own entries in its unit: the scale error dimensionless, each
        run's bias rad/s).
    """
    cov, names = plan_bound(robot, runs, noise, reference, step_hz, model_only=False)
    mcov, mnames = model_block(cov, names)
    if not noise.gyro:
        return mcov, mnames, {}
    c0, n0 = plan_bound(robot, runs, noise.without_gyro(), reference, step_hz)
    assert n0 == mnames
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    info = {"std_same_runs": np.sqrt(np.maximum(np.diag(c0), 0.0)).tolist(),
            "nuisance_std": {n: float(v) for n, v in zip(names, std, strict=True)
                             if not is_model_parameter(n)}}
    return mcov, mnames, info


def report_std(cov: Array, names: Sequence[str]) -> dict[str, float]:
    """Standard deviations in report units: ``skew_1_deg``, ..., ``radius_m``, ``arm_m``."""
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    out: dict[str, float] = {}
    for name, s in zip(names, std, strict=True):
        base = name.split("_")[0]
        unit, factor = _UNITS.get(base, ("", 1.0))
        out[f"{name}_{unit}" if unit else name] = float(s * factor)
    return out


# --------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class Plan:
    """A planned calibration motion and what it promises.

    Attributes
    ----------
    reference : {"mocap", "fixes"}
    robot : Robot
        The nominal robot it was planned for.
    runs : tuple of PlannedRun
    limits : PlanLimits
    noise : PlanNoise
    covariance : ndarray, shape (P, P)
        Cramer-Rao bound of the ``P`` = 5 model parameters at the nominal robot (rad, m); with
        a gyro, with its scale error and biases unknown (:func:`model_block`).
    names : tuple of str
    pattern : ndarray
        The optimised search vector (mocap: ``[rotation_rad, step_rad, turns, ...]`` of
        :func:`pattern_waypoints`, turns in whole turns; fixes: rows ``[body_dir_rad,
        turn_frac]``, one per run, of :func:`line_waypoints`).
    baseline : dict
        Name, bound (``std``, rad and m) and peak demands of the comparison motion (mocap:
        ``exciting`` at the same duration), or empty.
    evaluations : int
        Bounds computed by the optimiser.
    gyro : dict
        Empty without a gyro; else what :func:`gyro_comparison` returns: ``std_same_runs``,
        the same runs' bound without the gyro (rad and m, in ``names``' order), and
        ``nuisance_std``, the std of the gyro's own entries (scale error, each run's bias in
        rad/s, ...).
    without_gyro : Plan or None
        With a gyro, the plan optimised without it (same budget and seed), for
        :meth:`ratio_to_no_gyro`; None without a gyro or when not compared.
    """

    reference: str
    robot: Robot
    runs: tuple[PlannedRun, ...]
    limits: PlanLimits
    noise: PlanNoise
    covariance: Array
    names: tuple[str, ...]
    pattern: Array
    baseline: Mapping[str, Any] = field(default_factory=dict)
    evaluations: int = 0
    gyro: Mapping[str, Any] = field(default_factory=dict)
    without_gyro: Plan | None = None

    @property
    def duration_s(self) -> float:
        """Total length of the runs, s."""
        return float(sum(r.duration_s for r in self.runs))

    @property
    def std(self) -> Array:
        """Predicted standard deviations (rad, m), shape (P,)."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    def std_report(self) -> dict[str, float]:
        """Predicted standard deviations in report units (:func:`report_std`)."""
        return report_std(self.covariance, self.names)

    def ratio_to_baseline(self) -> dict[str, float]:
        """Predicted std over the baseline's, per parameter (empty without a baseline)."""
        if "std" not in self.baseline:
            return {}
        base = np.asarray(self.baseline["std"], dtype=float)
        return dict(zip(self.names, map(float, self.std / base), strict=True))

    def std_same_runs_without_gyro(self) -> Array | None:
        """These runs' predicted std without the gyro (rad, m), shape (P,); None without one."""
        if "std_same_runs" not in self.gyro:
            return None
        return np.asarray(self.gyro["std_same_runs"], dtype=float)

    def ratio_to_no_gyro(self) -> dict[str, float]:
        """Predicted std over that of the plan made without the gyro: what the gyro buys.

        Per parameter; empty without a gyro (or without that plan).
        """
        if self.without_gyro is None:
            return {}
        return dict(zip(self.names, map(float, self.std / self.without_gyro.std), strict=True))

    def ratio_to_same_runs_without_gyro(self) -> dict[str, float]:
        """Predicted std over that of these runs without the gyro (how much they rely on it)."""
        base = self.std_same_runs_without_gyro()
        if base is None:
            return {}
        return dict(zip(self.names, map(float, self.std / base), strict=True))


def objective(cov: Array, names: Sequence[str] | None = None) -> float:
    """Mean log standard deviation: log of the geometric mean of the parameter std.

    Parameters
    ----------
    cov : ndarray, shape (P, P)
        A bound (rad, m).
    names : sequence of str, optional
        Its entry names: then only the model parameters count (:func:`model_block`), not a
        gyro's nuisance entries. Without names every entry counts.
    """
    if names is not None:
        cov = model_block(cov, names)[0]
    d = np.diag(cov)
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        return float("inf")
    return float(0.5 * np.mean(np.log(d)))


#: Starting patterns of the mocap search: the turns (in whole turns) of successive chords of the
#: inscribed triangle. Two turns keep the heading; 5/3 turns rotate it by 240 deg per cycle,
#: which hands each wheel's chord to the next wheel (a 120-degree robot looks the same).
_MOCAP_STARTS = ((2, 0, 0, 0), (5 / 3, 0, 0, 0), (2, 0, 0, -2, 0, 0), (2, 0, 0, 0, -2, 0, 0, 0))


def _mocap_start(robot: Robot, turns: Sequence[float]) -> Array:
    """Search vector ``[rotation, step_1, turns_1, ...]`` of a triangle pattern with turns."""
    rows = [[2.0 * math.pi / 3.0, float(m)] for m in turns]
    return np.concatenate([[float(robot.beta[0])], np.ravel(rows)])


def _mocap_pattern(x: Array) -> tuple[float, Array]:
    """Rotation and pattern rows ``[step_rad, turn_rad]`` of a search vector (turns in turns)."""
    rows = x[1:].reshape(-1, 2) * np.array([1.0, 2.0 * math.pi])
    return float(x[0]), rows


def _fixes_initial(n_runs: int) -> Array:
    """A start for the fixes runs: lines in directions spread over a half turn, half turning."""
    rows = []
    for i in range(n_runs):
        turning = i % 2 == 1
        rows.append([math.pi * i / n_runs, (0.8 if (i // 2) % 2 == 0 else -0.8) if turning
                     else 0.0])
    return np.array(rows)


def _optimise(fun: Callable[[Array], float], x0: Array, rng: np.random.Generator,
              max_evals: int, restarts: int) -> tuple[Array, float, int]:
    """Nelder-Mead from ``x0`` and from ``restarts`` random perturbations of the best point.

    The budget ``max_evals`` is shared among the starts; a start whose share cannot pay for its
    first simplex is skipped. Returns the best point, its value and the evaluations made (which
    may exceed a share by the few evaluations of Nelder-Mead's last iteration).
    """
    best_x, best_f = x0.copy(), fun(x0)
    evals = 1
    budget = max(max_evals - 1, 0)
    starts = [x0] + [None] * restarts
    for k, start in enumerate(starts):
        share = budget // (len(starts) - k)
        if share < x0.size + 1:  # not even one simplex: keep the best so far
            continue
        if start is None:
            start = best_x + rng.normal(0.0, 0.3, size=best_x.shape)
        res = minimize(fun, start, method="Nelder-Mead",
                       options={"maxfev": share, "xatol": 1e-3, "fatol": 1e-4,
                                "initial_simplex": _simplex(start, 0.25)})
        budget -= int(res.nfev)
        evals += int(res.nfev)
        if res.fun < best_f:
            best_x, best_f = np.asarray(res.x, dtype=float), float(res.fun)
    return best_x, best_f, evals


def _simplex(x0: Array, step: float) -> Array:
    n = x0.size
    sim = np.tile(x0, (n + 1, 1))
    for i in range(n):
        sim[i + 1, i] += step
    return sim


def plan_mocap(robot: Robot, duration_s: float, limits: PlanLimits,
               noise: PlanNoise | None = None, rng: np.random.Generator | None = None, *,
               max_evals: int = 300, restarts: int = 1,
               search_duration_s: float | None = None, baseline: bool = True,
               determined: bool = True, log: Callable[[str], None] = lambda m: None) -> Plan:
    """Plan one mocap excitation of ``duration_s`` that minimises the bound within the limits.

    The search vector is the pattern of :func:`pattern_waypoints` (its rotation, then a step
    round the disc and a turn per chord). The search starts from the best of a few triangle
    patterns (straight chords across each wheel, and chords that turn twice round while they
    drive) and runs Nelder-Mead on :func:`objective`.

    Parameters
    ----------
    robot : Robot
        Nominal robot.
    duration_s : float
        Length of the run, s.
    limits : PlanLimits
    noise : PlanNoise, optional
    rng : numpy.random.Generator, optional
        Restarts of the optimiser and the baseline's ``exciting`` draw (default seed 0).
    max_evals : int
        Bounds the optimiser may compute.
    restarts : int
        Random restarts after the first Nelder-Mead run.
    search_duration_s : float, optional
        Duration the pattern is optimised at (default ``min(duration_s, 60)``); the bound of a
        repeated pattern scales about as ``1 / duration`` (:func:`target_factor`).
    baseline : bool
        Also bound ``exciting`` (drawn from ``rng``) at the same duration, for
        :meth:`Plan.ratio_to_baseline`.
    determined : bool
        Refuse a plan that cannot determine the calibration (:func:`check_determined`).
    log : callable
        Receives progress lines.

    Returns
    -------
    Plan

    Raises
    ------
    InputError
        For a plan too large to compute (:func:`check_plan_size`).
    EstimateUnreliable
        With ``determined``, for a plan that cannot determine the calibration.
    """
    noise = noise or PlanNoise()
    check_gyro("mocap", noise)
    rng = rng or np.random.default_rng(0)
    d = _positive_duration(duration_s)
    d_search = min(d, 60.0) if search_duration_s is None else _positive_duration(
        search_duration_s)
    check_plan_size("mocap", max(d, d_search), noise, max_evals=max_evals)

    def runs_for(x: Array, dur: float) -> tuple[PlannedRun, ...]:
        rot, rows = _mocap_pattern(x)
        wp, acc = pattern_waypoints(robot, rows, dur, limits, rot)
        return (PlannedRun.make("run_01", wp, acc, dur),)

    def fun(x: Array) -> float:
        try:
            cov, names = plan_bound(robot, runs_for(x, d_search), noise, "mocap")
        except (InputError, EstimateUnreliable, RuntimeError):
            return float("inf")
        return objective(cov, names)

    starts = [_mocap_start(robot, m) for m in _MOCAP_STARTS]
    scores = [fun(x) for x in starts]
    x0 = starts[int(np.argmin(scores))]
    log(f"plan: optimising a {(x0.size - 1) // 2}-chord pattern at {d_search:g} s "
        f"(up to {max_evals} bounds)")
    x, _, evals = _optimise(fun, x0, rng, max(max_evals - len(starts), 0), restarts)
    runs = runs_for(x, d)
    cov, names = plan_bound(robot, runs, noise, "mocap")
    base: dict[str, Any] = {}
    if baseline:
        base = baseline_bound(robot, exciting(rng, d), d, noise)
    plan = Plan("mocap", robot, runs, limits, noise, cov, names, x, base, evals + len(starts))
    if determined:
        check_determined(plan)
    return plan


def baseline_bound(robot: Robot, trajectory: Trajectory, duration_s: float,
                   noise: PlanNoise) -> dict[str, Any]:
    """Bound and peak demands of a comparison motion (mocap reference)."""
    run = PlannedRun(trajectory.name, np.zeros((0, 4)), 0.0, trajectory, duration_s)
    cov, _ = plan_bound(robot, [run], noise, "mocap")
    pk = motion_peaks(trajectory, robot)
    return {"name": trajectory.name, "std": np.sqrt(np.diag(cov)).tolist(),
            "peaks": {k: float(v) for k, v in vars(pk).items()}}


def plan_fixes(robot: Robot, n_runs: int, max_run_s: float, limits: PlanLimits,
               noise: PlanNoise | None = None, rng: np.random.Generator | None = None, *,
               max_evals: int = 300, restarts: int = 1, compare_without_gyro: bool = True,
               determined: bool = True, log: Callable[[str], None] = lambda m: None) -> Plan:
    """Plan ``n_runs`` open runs between pose fixes that minimise the bound within the limits.

    Parameters
    ----------
    robot : Robot
    n_runs : int
        Number of runs (each needs a start and an end mark).
    max_run_s : float
        Longest run, s.
    limits : PlanLimits
        ``max_extent_m`` is the longest distance from a run's start to its end mark.
    noise : PlanNoise, optional
    rng : numpy.random.Generator, optional
    max_evals, restarts : int
        Optimiser budget (see :func:`plan_mocap`).
    compare_without_gyro : bool
        With a gyro, also plan without it (the same budget, from the same state of ``rng``:
        the plan ``noise.without_gyro()`` gives), for :meth:`Plan.ratio_to_no_gyro`. With
        it the plan takes about twice as long (a bound with the gyro costs about 1.6x one
        without).
    determined : bool
        Refuse a plan that cannot determine the calibration (:func:`check_determined`).
    log : callable

    Returns
    -------
    Plan
        No baseline. With a gyro (``noise.gyro_sigma_radps``) the runs are optimised for the
        bound with the gyro (model parameters only, the gyro's scale error and biases
        unknown); :attr:`Plan.gyro` holds the same runs' bound without it (one more bound)
        and :attr:`Plan.without_gyro` the plan made without it.
    """
    noise = noise or PlanNoise()
    rng = rng or np.random.default_rng(0)
    if int(n_runs) != n_runs or n_runs < 2:
        raise InputError(f"the number of runs must be an integer >= 2, got {n_runs!r}")
    run_s = _positive_duration(max_run_s)
    check_plan_size("fixes", run_s, noise, n_runs=int(n_runs), max_evals=max_evals)
    rng_without = copy.deepcopy(rng) if noise.gyro and compare_without_gyro else None

    def runs_for(x: Array) -> tuple[PlannedRun, ...]:
        out = []
        for i, (direction, frac) in enumerate(x.reshape(-1, 2)):
            rows, acc = line_waypoints(robot, float(direction), float(frac), limits, run_s)
            out.append(PlannedRun.make(f"run_{i + 1:02d}", rows, acc))
        return tuple(out)

    def fun(x: Array) -> float:
        try:
            cov, names = plan_bound(robot, runs_for(x), noise, "fixes")
        except (InputError, EstimateUnreliable, RuntimeError):
            return float("inf")
        return objective(cov, names)

    x0 = _fixes_initial(int(n_runs)).ravel()
    log(f"plan: optimising {n_runs} open runs (up to {max_evals} bounds"
        + (", with the gyro)" if noise.gyro else ")"))
    x, _, evals = _optimise(fun, x0, rng, max_evals, restarts)
    runs = runs_for(x)
    cov, names, gyro = gyro_comparison(robot, runs, noise, "fixes")
    without = None
    if rng_without is not None:
        log("plan: the same search without the gyro, to compare")
        without = plan_fixes(robot, n_runs, max_run_s, limits, noise.without_gyro(),
                             rng_without, max_evals=max_evals, restarts=restarts,
                             determined=False, log=log)
    plan = Plan("fixes", robot, runs, limits, noise, cov, names, x.reshape(-1, 2), {}, evals,
                gyro, without)
    if determined:
        check_determined(plan)
    return plan


def replan_duration(plan: Plan, duration_s: float) -> Plan:
    """A mocap plan's pattern driven for another duration, with its bound recomputed."""
    if plan.reference != "mocap":
        raise InputError("only a mocap plan has a duration to change; repeat the runs of a "
                         "fixes plan (repeat_runs)")
    d = _positive_duration(duration_s)
    rot, rows = _mocap_pattern(plan.pattern)
    wp, acc = pattern_waypoints(plan.robot, rows, d, plan.limits, rot)
    runs = (PlannedRun.make("run_01", wp, acc, d),)
    cov, names = plan_bound(plan.robot, runs, plan.noise, "mocap")
    return replace(plan, runs=runs, covariance=cov, names=names)


def repeat_runs(plan: Plan, times: int) -> Plan:
    """A fixes plan with its set of runs driven ``times`` times, with its bound recomputed.

    With a gyro the bounds without it (these runs, and the plan made without it, repeated as
    often) are recomputed too (the gyro's scale error is shared by all runs, so the bound with
    it does not scale exactly as ``1 / times``).
    """
    if int(times) != times or times < 1:
        raise InputError(f"times must be a positive integer, got {times!r}")
    base = plan.runs
    runs = tuple(PlannedRun.make(f"run_{k + 1:02d}", r.waypoints, r.accel_mps2, r.duration_s)
                 for k, r in enumerate(list(base) * int(times)))
    cov, names, gyro = gyro_comparison(plan.robot, runs, plan.noise, plan.reference)
    without = None if plan.without_gyro is None else repeat_runs(plan.without_gyro, times)
    return replace(plan, runs=runs, covariance=cov, names=names, gyro=gyro,
                   without_gyro=without)


def plan_for_target(plan: Plan, target: Mapping[str, float], max_duration_s: float = 1800.0,
                    log: Callable[[str], None] = lambda m: None) -> tuple[Plan, float]:
    """Lengthen a plan until its bound meets a target standard deviation.

    The bound of a repeated motion scales about as ``1 / duration`` (exactly so for repeated
    independent fixes runs; for the mocap pattern the variance halves to within about 20 % per
    doubling, the rest from where the last segment is cut): the duration is scaled by
    :func:`target_factor`, the bound recomputed there, and the scaling repeated (at most four
    times) until the target is met.

    Parameters
    ----------
    plan : Plan
    target : mapping
        From :func:`parse_target`.
    max_duration_s : float
        Longest total motion to plan, s.
    log : callable

    Returns
    -------
    plan : Plan
        The plan meeting the target (``plan`` itself if it already does).
    time_s : float
        Its total motion time, s.

    Raises
    ------
    EstimateUnreliable
        If the target needs more than ``max_duration_s`` (exit code 1), naming the time it
        would need.
    """
    current = plan
    for _ in range(5):
        factor = target_factor(current.std_report(), target)
        if factor <= 1.0:
            return current, current.duration_s
        need = current.duration_s * factor
        if need > max_duration_s:
            raise EstimateUnreliable(
                f"the target needs about {need:.0f} s of this motion (the bound scales as "
                f"1 / duration), more than the {max_duration_s:g} s allowed: relax the target "
                "or allow a longer plan")
        if current.reference == "mocap":
            current = replan_duration(current, math.ceil(need * 1.02))
        else:
            times = math.ceil(factor * len(current.runs) / len(plan.runs) - 1e-9)
            current = repeat_runs(plan, max(times, 2))
        log(f"plan: {current.duration_s:.0f} s of motion for the target")
    if target_factor(current.std_report(), target) > 1.0:
        raise EstimateUnreliable("the bound did not reach the target when the plan was "
                                 "lengthened; relax the target")
    return current, current.duration_s


def _positive_duration(value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"duration must be positive and finite, got {value!r} s")
    return v


# --------------------------------------------------------------------------- targets
_TARGET_KEYS = ("skew_deg", "radius_m", "arm_m")


def parse_target(spec: str) -> dict[str, float]:
    """Parse a target spec such as ``skew_deg=0.01,radius_m=2e-6``.

    Keys: ``skew_deg`` (every skew), ``radius_m``, ``arm_m``, or a single parameter in report
    units (``skew_2_deg``). Values are positive standard deviations.

    Raises
    ------
    InputError
        On a malformed item, an unknown key or a value that is not positive.
    """
    out: dict[str, float] = {}
    items = [s for s in re.split(r"[,\s]+", spec.strip()) if s]
    if not items:
        raise InputError("--target-std needs at least one KEY=VALUE item, e.g. skew_deg=0.01")
    for item in items:
        key, sep, val = item.partition("=")
        if not sep:
            raise InputError(f"--target-std item {item!r} is not KEY=VALUE")
        if key not in _TARGET_KEYS and not re.fullmatch(r"skew_\d+_deg", key):
            raise InputError(f"--target-std key {key!r}: expected one of "
                             f"{', '.join(_TARGET_KEYS)} or skew_<i>_deg")
        try:
            v = float(val)
        except ValueError:
            raise InputError(f"--target-std {key}: {val!r} is not a number") from None
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"--target-std {key} must be positive, got {val}")
        out[key] = v
    return out


def target_factor(std_report: Mapping[str, float], target: Mapping[str, float]) -> float:
    """How many times longer the motion must last to meet the target (bound ~ 1 / duration).

    Returns ``max_k (std_k / target_k)^2`` over the parameters the target names.
    """
    factor = 0.0
    for key, want in target.items():
        if key == "skew_deg":
            have = [v for k, v in std_report.items() if re.fullmatch(r"skew_\d+_deg", k)]
        else:
            have = [std_report[key]] if key in std_report else []
        if not have:
            raise InputError(f"--target-std {key}: the plan has no such parameter "
                             f"(it has {', '.join(std_report)})")
        factor = max(factor, max(have) ** 2 / want**2)
    return factor
