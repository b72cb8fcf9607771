"""What a plan may ask of the robot: sizes and ranges checked before work, the drive's speed and
acceleration limits (:class:`PlanLimits`), and the peaks of a motion against them."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from calib.budget import check_count, check_memory
from calib.errors import InputError
from calib.robot import Robot
from sim.dynamic import DynamicParams
from sim.motor import RPM
from sim.power import max_admissible_accel
from sim.trajectories import Trajectory

if TYPE_CHECKING:
    from sim.plan.noise import PlanNoise

#: Ground-truth references ``omnical plan --reference`` accepts.
REFERENCES = ("mocap", "fixes")

#: Default extent (m) of the motion round its start: a capture volume, a floor.
DEFAULT_EXTENT_M = {"mocap": 1.5, "fixes": 4.0}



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


def check_reference(reference: str) -> None:
    """Raise :class:`InputError` unless ``reference`` is one of :data:`REFERENCES`."""
    if reference not in REFERENCES:
        raise InputError(f"unknown reference {reference!r}: expected one of "
                         f"{', '.join(REFERENCES)}")


def positive_duration(value: float) -> float:
    """``value`` as a float, s; raises :class:`InputError` unless positive and finite."""
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"duration must be positive and finite, got {value!r} s")
    return v
