"""Sensors on the simulated motion (encoders, mocap, gyro) and the one-call :func:`simulate_run`.

- **Encoders** sample the true wheel angle at ``rate_hz`` (stamps ``k / rate_hz`` from 0). The
  counter holds ``floor(angle * sign * ticks_per_rev / (2 pi) + u)``, where ``u`` in [0, 1) is
  the wheel's unknown start position inside a tick (random by default), so the first sample is 0
  and every sample is an integer, as a real counter is. The :class:`calib.runlog.RunLog` holds
  these cumulative *unwrapped* ticks. A finite counter register (``counter_bits`` 16 or 32)
  matters only where raw counters are stored, i.e. CSV: the setting travels in
  ``RunLog.meta["counter_bits"]``, and ``omnical simulate --format csv`` writes what the
  register holds (:func:`wrap_counter`, unsigned); ``calib.io``'s CSV reader unwraps it when
  given ``counter_bits`` (``--counter-bits``), as CONVENTIONS section 3 says, with
  :func:`calib.io.counters.unwrap_counter` (importable here too). MCAP joint positions are
  angles and never wrap.
- **Mocap** reports the pose of the mocap body, ``base * extrinsic`` (the truth calibration's
  ``mocap_extrinsic``), at ``rate_hz``. A sample stamped ``t`` measures the pose at
  ``t - latency_s`` (a clock offset looks the same), with independent normal noise of standard
  deviation ``sigma_pos_m`` on each of x and y and ``sigma_yaw_deg`` on yaw. Each sample is
  dropped with probability ``dropout_prob`` and, if kept, is an outlier with probability
  ``outlier_prob`` (an extra normal error of ``outlier_pos_m`` per axis and ``outlier_yaw_deg``).
- **Gyro** (optional) reports the true yaw rate at ``rate_hz`` plus ``bias_radps`` plus white
  noise of ``sigma_radps``.

Random streams: :func:`simulate_run` spawns independent child generators from the one it is
given (motion, encoder phases, mocap, gyro), so switching one sensor's noise on does not change
another's draws, and the result does not depend on the chunk size.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from calib import se2
from calib._typing import Array, BoolArray, IntArray
from calib.errors import InputError
from calib.robot import Calibration, Robot
from calib.runlog import RunLog
from sim.kinematic import (
    DRIVES,
    SlipSettings,
    StepChunk,
    array_source,
    iter_motion,
    kinematic_source,
    step_count,
)
from sim.trajectories import Trajectory
from sim.truth import as_calibration

if TYPE_CHECKING:
    from calib.io.counters import unwrap_counter as unwrap_counter


def __getattr__(name: str) -> Any:
    """``unwrap_counter`` (:func:`calib.io.counters.unwrap_counter`, re-exported by ``sim``),
    imported on first use: ``calib.io`` is not loaded with the simulator's command line."""
    if name == "unwrap_counter":
        from calib.io.counters import unwrap_counter

        return unwrap_counter
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


MODES = ("kinematic", "dynamic")


def _check(obj: object, name: str, value: float, *, positive: bool = False,
           upper: float | None = None) -> None:
    cls = type(obj).__name__
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{cls}.{name} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise InputError(f"{cls}.{name} must be positive, got {value!r}")
    if not positive and value < 0:
        raise InputError(f"{cls}.{name} must be >= 0, got {value!r}")
    if upper is not None and value > upper:
        raise InputError(f"{cls}.{name} must be at most {upper}, got {value!r}")


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class EncoderSettings:
    """Wheel encoders.

    Attributes
    ----------
    rate_hz : float
        Sample rate in Hz.
    counter_bits : int or None
        Width of the counter register (16 or 32) for writers that store raw counters (CSV);
        None: an unbounded counter. The RunLog always holds unwrapped ticks.
    random_phase : bool
        Start each wheel at a random position inside a tick (True) or exactly on an edge.
    jitter_s : float
        Each wheel is read ``N(0, jitter_s^2)`` s off its stamp, independently per sample and
        wheel (a logger that polls the wheels one by one): its angle is off by its rate times
        that (:attr:`calib.estimate.noise.NoiseModel.stamp_jitter_s`). 0: none.
    """

    rate_hz: float = 100.0
    counter_bits: int | None = None
    random_phase: bool = True
    jitter_s: float = 0.0

    def __post_init__(self) -> None:
        _check(self, "rate_hz", self.rate_hz, positive=True)
        _check(self, "jitter_s", self.jitter_s)
        if self.counter_bits not in (None, 16, 32):
            raise InputError(f"EncoderSettings.counter_bits must be 16, 32 or None, got "
                             f"{self.counter_bits!r}")


@dataclass(frozen=True)
class MocapSettings:
    """Ground truth from motion capture.

    Attributes
    ----------
    rate_hz : float
        Sample rate in Hz.
    sigma_pos_m : float
        Standard deviation of the position noise per axis, m.
    sigma_yaw_deg : float
        Standard deviation of the yaw noise, deg.
    latency_s : float
        A sample stamped ``t`` measures the pose at ``t - latency_s`` (may be negative).
    dropout_prob : float
        Probability that a sample is missing.
    outlier_prob : float
        Probability that a kept sample is an outlier.
    outlier_pos_m, outlier_yaw_deg : float
        Standard deviations of an outlier's extra error (m per axis, deg).
    enabled : bool
        Whether the log carries ground truth at all.
    """

    rate_hz: float = 100.0
    sigma_pos_m: float = 0.0005
    sigma_yaw_deg: float = 0.1
    latency_s: float = 0.0
    dropout_prob: float = 0.0
    outlier_prob: float = 0.0
    outlier_pos_m: float = 0.05
    outlier_yaw_deg: float = 5.0
    enabled: bool = True

    def __post_init__(self) -> None:
        _check(self, "rate_hz", self.rate_hz, positive=True)
        for key in ("sigma_pos_m", "sigma_yaw_deg", "outlier_pos_m", "outlier_yaw_deg"):
            _check(self, key, getattr(self, key))
        if not (isinstance(self.latency_s, (int, float)) and math.isfinite(self.latency_s)):
            raise InputError(f"MocapSettings.latency_s must be finite, got {self.latency_s!r}")
        _check(self, "dropout_prob", self.dropout_prob, upper=0.99)
        _check(self, "outlier_prob", self.outlier_prob, upper=1.0)


@dataclass(frozen=True)
class GyroSettings:
    """A yaw-rate gyro.

    Attributes
    ----------
    rate_hz : float
        Sample rate in Hz.
    sigma_radps : float
        Standard deviation of the white noise per sample, rad/s.
    bias_radps : float
        Constant bias, rad/s.
    """

    rate_hz: float = 200.0
    sigma_radps: float = 0.002
    bias_radps: float = 0.0

    def __post_init__(self) -> None:
        _check(self, "rate_hz", self.rate_hz, positive=True)
        _check(self, "sigma_radps", self.sigma_radps)
        if not math.isfinite(self.bias_radps):
            raise InputError(f"GyroSettings.bias_radps must be finite, got {self.bias_radps!r}")


@dataclass(frozen=True)
class SensorSettings:
    """All sensors of a simulated run (gyro off by default)."""

    encoder: EncoderSettings = field(default_factory=EncoderSettings)
    mocap: MocapSettings = field(default_factory=MocapSettings)
    gyro: GyroSettings | None = None


# --------------------------------------------------------------------------- the result
@dataclass(frozen=True)
class SimResult:
    """A simulated run: the log as a robot would record it, and the truth behind it.

    Attributes
    ----------
    log : RunLog
        Encoder ticks (unwrapped, integer-valued), noisy mocap poses (with dropouts and
        outliers), gyro if enabled. ``meta`` holds ``simulated``, ``mode``, ``drive``,
        ``trajectory``, ``step_hz`` and ``counter_bits``.
    truth : Calibration
        The true robot and mocap extrinsic.
    nominal : Robot
    trajectory : Trajectory
    sensors : SensorSettings
    slip : SlipSettings
    mode, drive : str
    step_hz : float
    truth_pose_t : ndarray, shape (M,)
        The kept mocap stamps (equal to ``log.gt_t``).
    truth_pose : ndarray, shape (M, 3)
        Noise-free true *base* pose at those stamps (no latency, no extrinsic).
    truth_mocap_pose : ndarray, shape (M, 3)
        What the mocap would report without noise and outliers (latency and extrinsic applied).
    outlier : ndarray of bool, shape (M,)
        Which kept mocap samples are outliers.
    truth_enc_pose : ndarray, shape (N, 3)
        True base pose at the encoder stamps.
    true_angle : ndarray, shape (N, n)
        Exact wheel angles at the encoder stamps before quantisation (rad, our sign).
    gyro_true : ndarray, shape (K,)
        True yaw rate at the gyro stamps (the mean of one internal sample per simulation step
        over one sample period centred on the stamp), rad/s.
    """

    log: RunLog
    truth: Calibration
    nominal: Robot
    trajectory: Trajectory
    sensors: SensorSettings
    slip: SlipSettings
    mode: str
    drive: str
    step_hz: float
    truth_pose_t: Array
    truth_pose: Array
    truth_mocap_pose: Array
    outlier: BoolArray
    truth_enc_pose: Array
    true_angle: Array
    gyro_true: Array


# --------------------------------------------------------------------------- counters
def wrap_counter(ticks: ArrayLike, bits: int, signed: bool = False) -> IntArray:
    """What a ``bits``-wide counter register holds for cumulative ticks.

    Parameters
    ----------
    ticks : array_like of int
        Unwrapped cumulative ticks, any shape.
    bits : int
        Register width (16 or 32).
    signed : bool
        Two's complement register (``[-2^(bits-1), 2^(bits-1))``) instead of unsigned
        (``[0, 2^bits)``).

    Returns
    -------
    ndarray of int64, same shape
    """
    if bits not in (16, 32):
        raise InputError(f"counter bits must be 16 or 32, got {bits!r}")
    t = np.asarray(ticks)
    if not np.all(np.isfinite(t)) or not np.all(np.floor(t) == t):
        raise InputError("counter ticks must be finite integers")
    m = np.int64(1) << bits
    raw = np.mod(t.astype(np.int64), m)
    if signed:
        raw = np.where(raw >= m // 2, raw - m, raw)
    return raw


# --------------------------------------------------------------------------- the run
def _stamps(duration_s: float, rate_hz: float) -> Array:
    n = math.floor(duration_s * rate_hz + 1e-9)
    return np.arange(n + 1) / float(rate_hz)


class _Sampler:
    """Collects chunk-wise samples of the motion at fixed, sorted query times.

    Only what is asked for is kept: ``what`` is a subset of ``{"pose", "twist", "angle"}``.
    """

    def __init__(self, t_query: Array, t_end: float, what: tuple[str, ...]) -> None:
        self.q = np.clip(t_query, 0.0, t_end)  # the robot is at rest before 0 and after the end
        self.what = what
        self.pose = np.empty((self.q.shape[0], 3)) if "pose" in what else np.zeros((0, 3))
        self.twist = np.empty((self.q.shape[0], 3)) if "twist" in what else np.zeros((0, 3))
        self.angle = np.zeros((0, 0))
        self.pos = 0

    def take(self, chunk: StepChunk, last: bool) -> None:
        t_hi = (chunk.k0 + chunk.xi.shape[0]) * chunk.dt
        hi = self.q.shape[0] if last else int(np.searchsorted(self.q, t_hi, side="left"))
        lo = self.pos
        if hi <= lo:
            return
        tq = self.q[lo:hi]
        if "pose" in self.what:
            self.pose[lo:hi] = chunk.pose_at(tq)
        if "twist" in self.what:
            self.twist[lo:hi] = chunk.twist_at(tq)
        if "angle" in self.what:
            if self.angle.shape[0] != self.q.shape[0]:
                self.angle = np.empty((self.q.shape[0], chunk.angle.shape[1]))
            self.angle[lo:hi] = chunk.angle_at(tq)
        self.pos = hi


def _gyro_steps(t: Array, rate_hz: float, step_hz: float, n_steps: int) -> tuple[IntArray, Array]:
    """Simulation steps each gyro sample averages over and their weights, both (K, m).

    Sample ``k`` reads the mean rate over ``(t_k - h/2, t_k + h/2]`` with ``h = 1 / rate_hz``:
    step ``j`` (``[j, j + 1) / step_hz``) weighs its overlap with that period over ``h``;
    steps outside the run weigh 0.
    """
    h = 1.0 / rate_hz
    lo, hi = t - 0.5 * h, t + 0.5 * h
    m = int(np.ceil(h * step_hz)) + 1
    steps = np.floor(lo * step_hz).astype(np.int64)[:, None] + np.arange(m)[None, :]
    s0, s1 = steps / step_hz, (steps + 1) / step_hz
    w = np.clip(np.minimum(s1, hi[:, None]) - np.maximum(s0, lo[:, None]), 0.0, None) / h
    w[(steps < 0) | (steps >= n_steps)] = 0.0
    return np.clip(steps, 0, max(n_steps - 1, 0)), w


def _check_robots(nominal: Robot, truth: Robot) -> None:
    if nominal.n_wheels != truth.n_wheels:
        raise InputError(f"nominal robot has {nominal.n_wheels} wheels, the truth "
                         f"{truth.n_wheels}")
    if nominal.wheel_names != truth.wheel_names:
        raise InputError(f"wheel names differ: nominal {list(nominal.wheel_names)}, truth "
                         f"{list(truth.wheel_names)}")
    if not math.isclose(nominal.ticks_per_rev, truth.ticks_per_rev):
        raise InputError(f"ticks_per_rev differs: nominal {nominal.ticks_per_rev}, truth "
                         f"{truth.ticks_per_rev}")


def _dynamic_motion(trajectory: Trajectory, n_steps: int, step_hz: float, nominal: Robot,
                    truth: Robot, options: Mapping[str, Any]) -> tuple[Array, Array]:
    """Per-step true twist and wheel rates from :func:`sim.dynamic.simulate_dynamic`.

    The dynamic model samples its state at the grid points; a step's twist (and wheel rate) is
    the mean of its two ends, which is what :mod:`sim.dynamic` integrates its own pose with.
    """
    try:
        from sim.dynamic import simulate_dynamic
    except ImportError as exc:
        raise InputError("dynamic mode not available (sim.dynamic cannot be imported)") from exc
    t_cmd = np.arange(n_steps + 1) / step_hz
    twist_cmd = trajectory.twist(t_cmd)
    out = simulate_dynamic(t_cmd, twist_cmd, nominal, truth, dt_s=1.0 / step_hz, **options)
    twist = np.asarray(out.twist, dtype=float)
    rates = np.asarray(out.wheel_rate, dtype=float)
    if twist.shape != (n_steps + 1, 3) or rates.shape != (n_steps + 1, truth.n_wheels):
        raise InputError(f"sim.dynamic returned shapes {twist.shape} and {rates.shape}, "
                         f"expected ({n_steps + 1}, 3) and ({n_steps + 1}, {truth.n_wheels})")
    return 0.5 * (twist[:-1] + twist[1:]), 0.5 * (rates[:-1] + rates[1:])


def simulate_run(nominal: Robot, truth: Robot | Calibration, trajectory: Trajectory,
                 duration_s: float, rng: np.random.Generator,
                 sensors: SensorSettings | None = None, slip: SlipSettings | None = None, *,
                 mode: str = "kinematic", drive: str = "body", step_hz: float = 1000.0,
                 start_pose: ArrayLike = (0.0, 0.0, 0.0), chunk_steps: int = 10_000,
                 name: str = "sim", dynamic_options: Mapping[str, Any] | None = None
                 ) -> SimResult:
    """Simulate one logged run: the true motion, then encoders, mocap and gyro on it.

    Parameters
    ----------
    nominal : Robot
        The robot as designed (what a controller would use; its names and resolution must match
        the truth's).
    truth : Robot or Calibration
        The true robot; a Calibration also carries the mocap marker offset.
    trajectory : Trajectory
        The body twist command.
    duration_s : float
        Length of the run in s (the robot stands still after the trajectory ends).
    rng : numpy.random.Generator
        The only source of randomness (child streams are spawned from it).
    sensors : SensorSettings, optional
        Defaults: encoders at 100 Hz, mocap at 100 Hz with 0.5 mm / 0.1 deg noise, no gyro.
    slip : SlipSettings, optional
        Default: no slip.
    mode : {"kinematic", "dynamic"}
        ``dynamic`` takes the true twist and wheel rates from
        :func:`sim.dynamic.simulate_dynamic` (the nominal robot drives the set-points, the
        true one moves); ``drive`` is then ignored. Slip settings still act on the encoders.
    drive : {"body", "wheels"}
        Kinematic mode: what follows the command exactly (see :mod:`sim.kinematic`).
    step_hz : float
        Integration rate in Hz.
    start_pose : array_like, shape (3,)
        Start pose of the base in the world frame.
    chunk_steps : int
        Integration steps per chunk (bounds memory on long runs).
    name : str
        Run name of the log.
    dynamic_options : mapping, optional
        Extra keyword arguments of :func:`sim.dynamic.simulate_dynamic` (``params``,
        ``controller``, ``interpolation``).

    Returns
    -------
    SimResult

    Raises
    ------
    InputError
        On bad settings, robots that do not match, or an unavailable mode.
    """
    sensors = sensors or SensorSettings()
    slip = slip or SlipSettings()
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    if drive not in DRIVES:
        raise InputError(f"drive must be one of {DRIVES}, got {drive!r}")
    cal = as_calibration(truth)
    true_robot = cal.robot
    _check_robots(nominal, true_robot)
    start = np.asarray(start_pose, dtype=float)
    if start.shape != (3,) or not np.all(np.isfinite(start)):
        raise InputError(f"start_pose must be 3 finite numbers, got {start_pose!r}")
    n_steps = step_count(duration_s, step_hz)
    t_end = n_steps / step_hz
    motion_rng, enc_rng, mocap_rng, gyro_rng = rng.spawn(4)

    if mode == "kinematic":
        source = kinematic_source(true_robot, trajectory, step_hz, nominal, drive)
    else:
        twist, rates = _dynamic_motion(trajectory, n_steps, step_hz, nominal, true_robot,
                                       dynamic_options or {})
        source = array_source(twist, rates, step_hz)

    enc, moc, gyr = sensors.encoder, sensors.mocap, sensors.gyro
    enc_t = _stamps(t_end, enc.rate_hz)
    gt_t_all = _stamps(t_end, moc.rate_hz) if moc.enabled else np.zeros(0)
    gy_t = _stamps(t_end, gyr.rate_hz) if gyr is not None else np.zeros(0)
    s_enc = _Sampler(enc_t, t_end, ("pose", "angle"))
    s_gt = _Sampler(gt_t_all, t_end, ("pose",))  # true base pose at the stamps
    s_meas = _Sampler(gt_t_all - moc.latency_s, t_end, ("pose",))  # what the mocap measures
    # The gyro reads the mean yaw rate over one sample period centred on its stamp (a MEMS
    # gyro's decimation filter, its group delay taken out of the stamp): the instantaneous rate
    # of smooth motion, without aliasing the simulator's white per-step slip into its samples.
    # The true rate is constant within a step: the mean weighs each step by its overlap with
    # the period (the robot rests before the first step and after the last).
    gy_steps, gy_weight = _gyro_steps(gy_t, gyr.rate_hz if gyr is not None else 1.0, step_hz,
                                      n_steps)
    gy_knots = np.unique(gy_steps)
    s_gy = _Sampler(np.asarray((gy_knots + 0.5) / step_hz, dtype=np.float64), t_end, ("twist",))
    chunks = iter_motion(source, n_steps, true_robot.n_wheels, step_hz, motion_rng, slip, start,
                         chunk_steps)
    for chunk in chunks:
        last = chunk.k0 + chunk.xi.shape[0] >= n_steps
        s_enc.take(chunk, last)
        s_gt.take(chunk, last)
        s_meas.take(chunk, last)
        s_gy.take(chunk, last)

    # encoders
    tpr = float(true_robot.ticks_per_rev)
    phase = enc_rng.uniform(0.0, 1.0, true_robot.n_wheels) if enc.random_phase else np.zeros(
        true_robot.n_wheels)
    angle = s_enc.angle
    if enc.jitter_s and enc_t.size > 1:
        # read off the stamp: the angle moves on by the wheel's rate times the timing error
        rate = np.asarray(np.gradient(angle, enc_t, axis=0), dtype=np.float64)
        angle = angle + rate * enc.jitter_s * enc_rng.standard_normal(angle.shape)
    counts = angle * true_robot.encoder_sign * (tpr / (2.0 * np.pi))
    ticks = np.floor(counts + phase) - np.floor(phase)

    # mocap: every draw is made whatever the settings, in a fixed order
    m = gt_t_all.shape[0]
    drop_u = np.asarray(mocap_rng.uniform(size=m))
    noise = mocap_rng.standard_normal((m, 3))
    out_u = np.asarray(mocap_rng.uniform(size=m))
    out_noise = mocap_rng.standard_normal((m, 3))
    ext = cal.mocap_extrinsic
    extr = np.array([ext.x_m, ext.y_m, math.radians(ext.yaw_deg)])
    clean = se2.compose(s_meas.pose, extr) if m else np.zeros((0, 3))
    is_out = out_u < moc.outlier_prob
    scale = np.array([moc.sigma_pos_m, moc.sigma_pos_m, math.radians(moc.sigma_yaw_deg)])
    out_scale = np.array([moc.outlier_pos_m, moc.outlier_pos_m,
                          math.radians(moc.outlier_yaw_deg)])
    meas = clean + noise * scale + np.where(is_out[:, None], out_noise * out_scale, 0.0)
    meas[:, 2] = se2.wrap_angle(meas[:, 2])
    keep = drop_u >= moc.dropout_prob

    # gyro
    gy_true = (np.sum(s_gy.twist[np.searchsorted(gy_knots, gy_steps), 2] * gy_weight, axis=1)
               if gy_t.size else np.zeros(0))
    gy_z = np.zeros(0)
    if gyr is not None:
        gy_z = gy_true + gyr.bias_radps + gyr.sigma_radps * gyro_rng.standard_normal(
            gy_t.shape[0])

    meta = {"simulated": True, "mode": mode, "drive": drive, "trajectory": trajectory.name,
            "step_hz": float(step_hz), "counter_bits": enc.counter_bits}
    log = RunLog(name=name, wheel_names=true_robot.wheel_names, enc_t=enc_t, ticks=ticks,
                 ticks_per_rev=tpr, gt_t=gt_t_all[keep], gt_pose=meas[keep], gyro_t=gy_t,
                 gyro_z=gy_z, source=f"<simulated {name}>", meta=meta)
    return SimResult(log=log, truth=cal, nominal=nominal, trajectory=trajectory,
                     sensors=sensors, slip=slip, mode=mode, drive=drive, step_hz=float(step_hz),
                     truth_pose_t=gt_t_all[keep], truth_pose=s_gt.pose[keep],
                     truth_mocap_pose=clean[keep], outlier=is_out[keep],
                     truth_enc_pose=s_enc.pose, true_angle=s_enc.angle, gyro_true=gy_true)
