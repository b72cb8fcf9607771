"""Kinematic mode: the true robot driven by a twist command, integrated at 1 kHz on SE(2).

Model (one step ``k`` of ``dt = 1 / step_hz``, constant twist within the step):

- **Body.** With ``drive="body"`` (the default) the body moves by exactly the commanded twist,
  evaluated at the step midpoint: ``xi_k = twist_cmd((k + 1/2) dt) * dt``. With
  ``drive="wheels"`` the motors track the wheel rates the *nominal* model asks for,
  ``w_cmd = W_nominal @ twist_cmd``, and the body moves by what the *true* wheels make of them,
  ``xi_k = W_true^-1 @ w_cmd * dt`` (the trajectory then drifts from the command as in the seed's
  Fig. 3). Poses chain with exact arcs (:func:`calib.se2.integrate`).
- **Wheels (what the encoders see).** The rolling wheel angle increment is ``W_true @ xi_k``
  (with ``drive="wheels"``: ``w_cmd * dt``). Slip acts on the *wheel*, not on the body: the
  body moves by ``xi_k`` whatever the slip, and wheel ``i``'s angle increment is multiplied by
  ``1 + slip_sigma * n_ik + b_ik``, where ``n_ik`` is standard normal drawn afresh for every
  step and wheel (so the per-step white slip, not a rate density: its effect on the angle
  shrinks as ``1/sqrt(step_hz)`` at a fixed ``slip_sigma``) and ``b_ik`` is the sum of the slip
  bursts active on that wheel (Poisson arrivals at ``burst_rate_hz``, each on one random wheel,
  lasting ``burst_duration_s``, with a slip ``N(0, burst_slip_sigma)`` held over the burst).
  The factor is clipped at 0: a wheel may skid locked, never turn backwards by slipping.
  Beside the relative slip, an additive **wheel walk** ``wheel_walk`` (rad/sqrt(s)): each step
  adds ``wheel_walk * sqrt(dt) * m_ik`` (``m_ik`` standard normal) to the wheel's rolling angle
  whatever the wheel's motion, the error the real OptiOdom wheels show (``calib.estimate.noise``).
- **Roller ripple.** The rolling radius of an omni wheel varies with its angle as the rollers
  pass under it: ``r_eff(phi) = r (1 + a cos(m phi + psi_i))`` with ``a = ripple_frac``,
  ``m = ripple_periods_per_rev`` and a random phase per wheel. The angle then solves
  ``dphi (1 + a cos(m phi + psi)) = ds`` with ``s`` the slipped rolling angle, i.e.
  ``phi + (a/m) [sin(m phi + psi) - sin(psi)] = s``, inverted by Newton's method (vectorised,
  exact; the mean radius over a revolution stays ``r``).

Everything is vectorised over steps (cumulative sums, one :func:`calib.se2.integrate` per chunk);
long runs are processed in chunks of ``chunk_steps`` with the state carried over, and the random
streams are drawn sequentially per chunk, so the result does not depend on the chunk size.
:func:`simulate_kinematic_reference` is a plain per-step loop of the same model for tests and
the benchmark.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib import kinematics, se2
from calib.errors import InputError
from calib.robot import Robot
from sim.trajectories import Trajectory

Array = NDArray[np.float64]

DRIVES = ("body", "wheels")


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class SlipSettings:
    """Wheel-ground contact: white slip, slip bursts and roller ripple (all off by default).

    Attributes
    ----------
    slip_sigma : float
        Standard deviation of the relative white slip per integration step (dimensionless:
        0.01 = 1 % of the step's wheel rotation).
    burst_rate_hz : float
        Mean rate of slip bursts (Poisson), 1/s.
    burst_duration_s : float
        Length of each burst in s.
    burst_slip_sigma : float
        Standard deviation of a burst's relative slip (dimensionless), held over the burst.
    ripple_frac : float
        Relative amplitude of the rolling radius ripple (0.005 = +-0.5 %).
    ripple_periods_per_rev : int
        Ripple periods per wheel revolution (the number of rollers passing under the wheel).
    wheel_walk : float
        Additive random walk of each wheel's angle, rad/sqrt(s) (0: none).
    """

    slip_sigma: float = 0.0
    burst_rate_hz: float = 0.0
    burst_duration_s: float = 0.3
    burst_slip_sigma: float = 0.3
    ripple_frac: float = 0.0
    ripple_periods_per_rev: int = 12
    wheel_walk: float = 0.0

    def __post_init__(self) -> None:
        for key in ("slip_sigma", "burst_rate_hz", "burst_slip_sigma", "ripple_frac",
                    "wheel_walk"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"SlipSettings.{key} must be finite and >= 0, got {v!r}")
        if not (math.isfinite(self.burst_duration_s) and self.burst_duration_s > 0):
            raise InputError(f"SlipSettings.burst_duration_s must be positive, got "
                             f"{self.burst_duration_s!r}")
        if self.ripple_frac >= 0.5:
            raise InputError(f"SlipSettings.ripple_frac must be below 0.5, got {self.ripple_frac}")
        if int(self.ripple_periods_per_rev) != self.ripple_periods_per_rev or \
                self.ripple_periods_per_rev < 1:
            raise InputError("SlipSettings.ripple_periods_per_rev must be a positive integer, "
                             f"got {self.ripple_periods_per_rev!r}")

    @property
    def active(self) -> bool:
        """Whether any slip or ripple is switched on."""
        return bool(self.slip_sigma or self.burst_rate_hz or self.ripple_frac or self.wheel_walk)


@dataclass(frozen=True)
class Bursts:
    """Slip bursts of a run: start (s), end (s), wheel index and relative slip, each shape (B,)."""

    start_s: Array
    end_s: Array
    wheel: NDArray[np.int64]
    slip: Array

    @classmethod
    def draw(cls, slip: SlipSettings, duration_s: float, n_wheels: int,
             rng: np.random.Generator) -> Bursts:
        """Draw the bursts of a run (count, then starts, wheels, slips)."""
        if slip.burst_rate_hz == 0:
            return cls(np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0))
        count = int(rng.poisson(slip.burst_rate_hz * duration_s))
        start = np.sort(rng.uniform(0.0, duration_s, count))
        wheel = rng.integers(0, n_wheels, count).astype(np.int64)
        value = rng.normal(0.0, slip.burst_slip_sigma, count)
        return cls(start, start + slip.burst_duration_s, wheel, value)

    def factor(self, t_mid: Array, n_wheels: int) -> Array:
        """The summed burst slip at step midpoints ``t_mid`` (N,), shape (N, n)."""
        out = np.zeros((t_mid.shape[0], n_wheels))
        if self.start_s.size == 0 or t_mid.size == 0:
            return out
        # difference array over the steps: +slip at the first step inside, -slip after the last
        lo = np.searchsorted(t_mid, self.start_s, side="left")
        hi = np.searchsorted(t_mid, self.end_s, side="left")
        diff = np.zeros((t_mid.shape[0] + 1, n_wheels))
        np.add.at(diff, (lo, self.wheel), self.slip)
        np.add.at(diff, (hi, self.wheel), -self.slip)
        return np.cumsum(diff[:-1], axis=0)


# --------------------------------------------------------------------------- ripple
def ripple_angle(s: ArrayLike, frac: float, periods: int, phase: ArrayLike,
                 iterations: int = 8) -> Array:
    """Wheel angle from the rolling angle under a rolling-radius ripple.

    Solves ``phi + (a/m) [sin(m phi + psi) - sin(psi)] = s`` for ``phi`` by Newton's method.

    Parameters
    ----------
    s : array_like, shape (N, n)
        Rolling angle (slip included) in rad, from the start.
    frac : float
        Ripple amplitude ``a`` (below 0.5).
    periods : int
        Ripple periods per revolution ``m``.
    phase : array_like, shape (n,)
        Ripple phase ``psi`` per wheel in rad.
    iterations : int
        Newton iterations (quadratic convergence; 8 reach machine precision for a < 0.1).

    Returns
    -------
    ndarray, shape (N, n)
        Wheel angle in rad.
    """
    s = np.asarray(s, dtype=float)
    if frac == 0:
        return s.copy()
    psi = np.asarray(phase, dtype=float)
    k = frac / periods
    phi = s.copy()
    for _ in range(iterations):
        arg = periods * phi + psi
        g = phi + k * (np.sin(arg) - np.sin(psi)) - s
        phi = phi - g / (1.0 + frac * np.cos(arg))
    return phi


# --------------------------------------------------------------------------- the core
def integrate_steps(xi: ArrayLike, roll: ArrayLike, factor: ArrayLike | None = None,
                    start_pose: ArrayLike = (0.0, 0.0, 0.0),
                    start_roll: ArrayLike | None = None) -> tuple[Array, Array]:
    """Chain body displacements into poses and slipped wheel increments into rolling angles.

    Parameters
    ----------
    xi : array_like, shape (N, 3)
        Body displacement of each step (m, m, rad).
    roll : array_like, shape (N, n)
        Rolling wheel angle increment of each step without slip, rad.
    factor : array_like, shape (N, n), optional
        Slip factor ``1 + slip`` per step and wheel (clipped at 0); None for no slip.
    start_pose : array_like, shape (3,)
        Pose before the first step (world frame).
    start_roll : array_like, shape (n,), optional
        Rolling angle before the first step (default zeros).

    Returns
    -------
    pose : ndarray, shape (N + 1, 3)
    s : ndarray, shape (N + 1, n)
        Cumulative slipped rolling angle in rad (the wheel angle before roller ripple).
    """
    roll = np.asarray(roll, dtype=float)
    inc = roll if factor is None else roll * np.maximum(np.asarray(factor, dtype=float), 0.0)
    s0 = np.zeros(roll.shape[1]) if start_roll is None else np.asarray(start_roll, dtype=float)
    s = np.empty((roll.shape[0] + 1, roll.shape[1]))
    s[0] = s0
    np.cumsum(inc, axis=0, out=s[1:])
    s[1:] += s0
    return se2.integrate(start_pose, xi), s


# --------------------------------------------------------------------------- motion sources
#: A motion source: ``(k0, k1) -> (xi (m, 3), roll (m, n), twist (m, 3))`` for steps k0..k1-1.
StepSource = Callable[[int, int], tuple[Array, Array, Array]]


def kinematic_source(truth: Robot, trajectory: Trajectory, step_hz: float,
                     nominal: Robot | None = None, drive: str = "body") -> StepSource:
    """The kinematic motion source of a true robot under a trajectory command.

    Parameters
    ----------
    truth : Robot
        The true robot.
    trajectory : Trajectory
        The body twist command.
    step_hz : float
        Integration rate in Hz.
    nominal : Robot, optional
        The robot the controller believes in (needed for ``drive="wheels"``).
    drive : {"body", "wheels"}
        What follows the command exactly: the body, or the wheel rates of the nominal model.

    Returns
    -------
    callable
        ``source(k0, k1)`` giving the body displacements, rolling wheel increments and true body
        twists of steps ``k0 .. k1 - 1``.
    """
    if drive not in DRIVES:
        raise InputError(f"drive must be one of {DRIVES}, got {drive!r}")
    w_true = truth.wheel_matrix()
    dt = 1.0 / step_hz
    if drive == "wheels":
        if nominal is None:
            raise InputError("drive='wheels' needs the nominal robot")
        w_nom = nominal.wheel_matrix()
        if w_nom.shape != w_true.shape:
            raise InputError("nominal and true robot have different wheel counts")
        f_true = kinematics.forward_matrix(w_true)

    def source(k0: int, k1: int) -> tuple[Array, Array, Array]:
        t_mid = (np.arange(k0, k1) + 0.5) * dt
        cmd = trajectory.twist(t_mid)
        if drive == "body":
            return cmd * dt, kinematics.inverse_kinematics(w_true, cmd) * dt, cmd
        rates = kinematics.inverse_kinematics(w_nom, cmd)
        tw = rates @ f_true.T
        return tw * dt, rates * dt, tw

    return source


def array_source(twist: ArrayLike, wheel_rates: ArrayLike, step_hz: float) -> StepSource:
    """A motion source from given per-step true body twists and true wheel rates.

    Used for the dynamic mode, whose model produces both at the integration rate.

    Parameters
    ----------
    twist : array_like, shape (N, 3)
        True body twist of each step (m/s, m/s, rad/s).
    wheel_rates : array_like, shape (N, n)
        True wheel rates of each step (rad/s), positive along the drive direction.
    step_hz : float
        Their rate in Hz.
    """
    tw = np.asarray(twist, dtype=float)
    wr = np.asarray(wheel_rates, dtype=float)
    if tw.ndim != 2 or tw.shape[1] != 3 or wr.ndim != 2 or wr.shape[0] != tw.shape[0]:
        raise InputError(f"twist must be (N, 3) and wheel_rates (N, n), got {tw.shape} and "
                         f"{wr.shape}")
    if not (np.all(np.isfinite(tw)) and np.all(np.isfinite(wr))):
        raise InputError("twist or wheel_rates contain NaN or infinite values")
    dt = 1.0 / step_hz

    def source(k0: int, k1: int) -> tuple[Array, Array, Array]:
        return tw[k0:k1] * dt, wr[k0:k1] * dt, tw[k0:k1]

    return source


# --------------------------------------------------------------------------- chunks
@dataclass(frozen=True)
class StepChunk:
    """The true motion over steps ``k0 .. k0 + m`` (grid points, so m + 1 of them).

    Attributes
    ----------
    k0 : int
        Index of the first grid point (time ``k0 * dt``).
    dt : float
        Step in s.
    pose : ndarray, shape (m + 1, 3)
        True base pose at the grid points (world frame).
    angle : ndarray, shape (m + 1, n)
        True wheel angle (what the encoders measure, before quantisation) in rad, our sign.
    xi : ndarray, shape (m, 3)
        Body displacement of each step.
    twist : ndarray, shape (m, 3)
        True body twist of each step (m/s, m/s, rad/s).
    """

    k0: int
    dt: float
    pose: Array
    angle: Array
    xi: Array
    twist: Array

    @property
    def t(self) -> Array:
        """Grid stamps in s, shape (m + 1,)."""
        return (self.k0 + np.arange(self.pose.shape[0], dtype=float)) * self.dt

    def _locate(self, t: Array) -> tuple[NDArray[np.intp], Array]:
        u = np.asarray(t, dtype=float) / self.dt - self.k0
        m = self.xi.shape[0]
        j = np.clip(np.floor(u).astype(np.intp), 0, max(m - 1, 0))
        return j, np.clip(u - j, 0.0, 1.0)

    def pose_at(self, t: ArrayLike) -> Array:
        """Exact pose at stamps inside the chunk (partial arc of the step), shape (K, 3)."""
        tq = np.asarray(t, dtype=float)
        if self.xi.shape[0] == 0:
            return np.repeat(self.pose[:1], tq.shape[0], axis=0)
        j, f = self._locate(tq)
        return se2.compose(self.pose[j], se2.exp(self.xi[j] * f[:, None]))

    def angle_at(self, t: ArrayLike) -> Array:
        """Wheel angles at stamps inside the chunk (linear within a step), shape (K, n)."""
        tq = np.asarray(t, dtype=float)
        if self.xi.shape[0] == 0:
            return np.repeat(self.angle[:1], tq.shape[0], axis=0)
        j, f = self._locate(tq)
        return self.angle[j] + f[:, None] * (self.angle[j + 1] - self.angle[j])

    def twist_at(self, t: ArrayLike) -> Array:
        """True body twist at stamps inside the chunk (constant within a step), shape (K, 3)."""
        tq = np.asarray(t, dtype=float)
        if self.xi.shape[0] == 0:
            return np.zeros((tq.shape[0], 3))
        j, _ = self._locate(tq)
        return self.twist[j]


def iter_motion(source: StepSource, n_steps: int, n_wheels: int, step_hz: float,
                rng: np.random.Generator, slip: SlipSettings | None = None,
                start_pose: ArrayLike = (0.0, 0.0, 0.0),
                chunk_steps: int = 10_000) -> Iterator[StepChunk]:
    """Integrate a motion source chunk by chunk.

    Parameters
    ----------
    source : callable
        From :func:`kinematic_source` or :func:`array_source`.
    n_steps : int
        Number of steps N (the run lasts ``N / step_hz`` s).
    n_wheels : int
    step_hz : float
    rng : numpy.random.Generator
        Spawns three streams: white slip, bursts, ripple phases.
    slip : SlipSettings, optional
    start_pose : array_like, shape (3,)
    chunk_steps : int
        Steps per chunk (memory: about 100 bytes per step).

    Yields
    ------
    StepChunk
        Consecutive chunks; each starts at the grid point where the previous one ended.
    """
    slip = slip or SlipSettings()
    if int(chunk_steps) != chunk_steps or chunk_steps < 1:
        raise InputError(f"chunk_steps must be a positive integer, got {chunk_steps!r}")
    dt = 1.0 / step_hz
    # The fourth stream (the walk) leaves the first three as they were without it.
    white_rng, burst_rng, ripple_rng, walk_rng = rng.spawn(4)
    bursts = Bursts.draw(slip, n_steps * dt, n_wheels, burst_rng)
    psi = ripple_rng.uniform(0.0, 2.0 * np.pi, n_wheels) if slip.ripple_frac else np.zeros(
        n_wheels)
    pose0 = np.asarray(start_pose, dtype=float).reshape(3)
    s0 = np.zeros(n_wheels)
    k0 = 0
    while True:
        k1 = min(k0 + int(chunk_steps), n_steps)
        xi, roll, twist = source(k0, k1)
        factor = None
        if slip.slip_sigma or bursts.start_s.size:
            factor = np.ones((k1 - k0, n_wheels))
            if slip.slip_sigma:
                factor += slip.slip_sigma * white_rng.standard_normal((k1 - k0, n_wheels))
            if bursts.start_s.size:
                factor += bursts.factor((np.arange(k0, k1, dtype=float) + 0.5) * dt, n_wheels)
        pose, s = integrate_steps(xi, roll, factor, pose0, s0)
        if slip.wheel_walk:
            walk = slip.wheel_walk * np.sqrt(dt) * walk_rng.standard_normal((k1 - k0, n_wheels))
            s[1:] += np.cumsum(walk, axis=0)
        angle = ripple_angle(s, slip.ripple_frac, slip.ripple_periods_per_rev, psi)
        yield StepChunk(k0, dt, pose, angle, xi, twist)
        pose0, s0 = pose[-1], s[-1]
        k0 = k1
        if k0 >= n_steps:
            return


@dataclass(frozen=True)
class Motion:
    """The whole true motion at the integration rate (for short runs, tests and plots).

    Attributes
    ----------
    t : ndarray, shape (N + 1,)
        Grid stamps in s.
    pose : ndarray, shape (N + 1, 3)
        True base pose, world frame.
    angle : ndarray, shape (N + 1, n)
        True wheel angles (encoder side, before quantisation) in rad, our sign.
    twist : ndarray, shape (N, 3)
        True body twist of each step.
    """

    t: Array
    pose: Array
    angle: Array
    twist: Array
    chunk: StepChunk = field(repr=False)


def simulate_kinematic(truth: Robot, trajectory: Trajectory, duration_s: float,
                       rng: np.random.Generator, slip: SlipSettings | None = None,
                       step_hz: float = 1000.0, nominal: Robot | None = None,
                       drive: str = "body", start_pose: ArrayLike = (0.0, 0.0, 0.0),
                       chunk_steps: int = 10_000) -> Motion:
    """Simulate the true motion in memory: poses and wheel angles at ``step_hz``.

    For long runs use :func:`sim.sensors.simulate_run`, which samples the sensors chunk by
    chunk instead of keeping every step.

    Parameters
    ----------
    truth : Robot
        The true robot (true skews, radii, arms).
    trajectory : Trajectory
        The command.
    duration_s : float
        Length in s (``round(duration_s * step_hz)`` steps).
    rng : numpy.random.Generator
    slip : SlipSettings, optional
    step_hz : float
        Integration rate in Hz.
    nominal : Robot, optional
        For ``drive="wheels"``.
    drive : {"body", "wheels"}
    start_pose : array_like, shape (3,)
    chunk_steps : int

    Returns
    -------
    Motion
    """
    n_steps = step_count(duration_s, step_hz)
    src = kinematic_source(truth, trajectory, step_hz, nominal, drive)
    chunks = list(iter_motion(src, n_steps, truth.n_wheels, step_hz, rng, slip, start_pose,
                              chunk_steps))
    pose = np.concatenate([chunks[0].pose[:1]] + [c.pose[1:] for c in chunks])
    angle = np.concatenate([chunks[0].angle[:1]] + [c.angle[1:] for c in chunks])
    xi = np.concatenate([c.xi for c in chunks])
    twist = np.concatenate([c.twist for c in chunks])
    whole = StepChunk(0, 1.0 / step_hz, pose, angle, xi, twist)
    return Motion(whole.t, pose, angle, twist, whole)


def simulate_kinematic_reference(truth: Robot, trajectory: Trajectory, duration_s: float,
                                 rng: np.random.Generator, slip: SlipSettings | None = None,
                                 step_hz: float = 1000.0,
                                 start_pose: ArrayLike = (0.0, 0.0, 0.0),
                                 command: str = "per-step") -> Motion:
    """:func:`simulate_kinematic` (``drive="body"``) as a plain per-step Python loop.

    The reference implementation for tests and ``benchmarks/bench_sim.py``. Every step asks the
    trajectory for its command (``command="per-step"``, one-element call; ``"presampled"``
    samples all step midpoints in one vectorised call first), computes the wheel rates, draws its
    slip, updates the active bursts, inverts the ripple and moves the pose by an exact arc in
    scalar Python. It draws the same random streams in the same order, so on the same generator
    state it gives the same motion up to rounding.
    """
    if command not in ("per-step", "presampled"):
        raise InputError(f"command must be 'per-step' or 'presampled', got {command!r}")
    slip = slip or SlipSettings()
    n_steps = step_count(duration_s, step_hz)
    n = truth.n_wheels
    dt = 1.0 / step_hz
    white_rng, burst_rng, ripple_rng, walk_rng = rng.spawn(4)
    bursts = Bursts.draw(slip, n_steps * dt, n, burst_rng)
    psi = ripple_rng.uniform(0.0, 2.0 * np.pi, n).tolist() if slip.ripple_frac else [0.0] * n
    w_rows = truth.wheel_matrix().tolist()
    cmd = trajectory.twist((np.arange(n_steps) + 0.5) * dt).tolist() if command == "presampled" \
        else []
    b_start, b_end = bursts.start_s.tolist(), bursts.end_s.tolist()
    b_wheel, b_slip = bursts.wheel.tolist(), bursts.slip.tolist()
    a, m = slip.ripple_frac, slip.ripple_periods_per_rev
    x, y, th = (float(v) for v in np.asarray(start_pose, dtype=float))
    s_roll = [0.0] * n
    phi = [0.0] * n
    poses = [(x, y, th)]
    angles = [tuple(phi)]
    nxt = 0
    active: list[int] = []
    for k in range(n_steps):
        t_mid = (k + 0.5) * dt
        if command == "per-step":
            cmd.append(trajectory.twist(np.array([t_mid]))[0].tolist())
        vx, vy, om = cmd[k]
        while nxt < len(b_start) and b_start[nxt] <= t_mid:
            active.append(nxt)
            nxt += 1
        active = [j for j in active if b_end[j] > t_mid]
        noise = white_rng.standard_normal(n).tolist() if slip.slip_sigma else [0.0] * n
        walk = walk_rng.standard_normal(n).tolist() if slip.wheel_walk else [0.0] * n
        for i in range(n):
            wr = w_rows[i][0] * vx + w_rows[i][1] * vy + w_rows[i][2] * om
            f = 1.0 + slip.slip_sigma * noise[i] + sum(b_slip[j] for j in active
                                                         if b_wheel[j] == i)
            s_roll[i] += wr * dt * max(f, 0.0) + slip.wheel_walk * math.sqrt(dt) * walk[i]
            p = s_roll[i]
            if a:
                for _ in range(8):
                    arg = m * p + psi[i]
                    p -= (p + a / m * (math.sin(arg) - math.sin(psi[i])) - s_roll[i]) / (
                        1.0 + a * math.cos(arg))
            phi[i] = p
        dx, dy, dth = vx * dt, vy * dt, om * dt
        if abs(dth) < 1e-4:
            ca = 1.0 - dth**2 / 6.0 + dth**4 / 120.0
            cb = dth / 2.0 - dth**3 / 24.0 + dth**5 / 720.0
        else:
            ca = math.sin(dth) / dth
            cb = (1.0 - math.cos(dth)) / dth
        lx, ly = ca * dx - cb * dy, cb * dx + ca * dy
        c, sn = math.cos(th), math.sin(th)
        x += c * lx - sn * ly
        y += sn * lx + c * ly
        th += dth
        poses.append((x, y, th))
        angles.append(tuple(phi))
    pose = np.array(poses)
    pose[:, 2] = se2.wrap_angle(pose[:, 2])
    angle = np.array(angles)
    twist = np.array(cmd).reshape(n_steps, 3)
    whole = StepChunk(0, dt, pose, angle, twist * dt, twist)
    return Motion(whole.t, pose, angle, twist, whole)


def step_count(duration_s: float, step_hz: float) -> int:
    """Number of integration steps of a run, ``round(duration_s * step_hz)`` (at least 1)."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"duration must be positive and finite, got {duration_s!r} s")
    if not (math.isfinite(step_hz) and step_hz > 0):
        raise InputError(f"step rate must be positive and finite, got {step_hz!r} Hz")
    return max(1, round(duration_s * step_hz))
