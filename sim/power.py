"""Power study of the drives (seed section 5, Fig. 6): can OMR IV do 10 km/h and 2 m/s^2?

For a pure translation of the platform at speed ``v`` with acceleration ``a`` along the same
direction ``phi`` of the body frame (``omega = 0``), the inverse of the dynamic mode's equations
(:mod:`sim.dynamic`) gives each wheel's demand:

- twist ``nu = v (cos phi, sin phi, 0)``, ``nu' = a (cos phi, sin phi, 0)``; wheel rates
  ``w = W nu``, ``w' = W nu'`` (true geometry);
- traction forces from the rigid body (seed eqs. 4-5): ``W^T diag(r) f = M_p nu'``
  (``omega = 0``: no rotating-frame term; for more than three wheels the least-norm split);
- gear output torque ``tau = J_w w' + c w + r f`` (eq. 6);
- motor shaft torque ``M_ext = tau / (n eta)`` when motoring, ``tau eta / n`` when braking;
- motor current from eq. 8: ``k i = J_mg n w' + b n w + M_ext``; voltage from eq. 7 in steady
  state of the current (constant acceleration): ``u = R i + k n w``;
- electrical power ``u i``, mechanical output power ``M_ext n w``.

Limits (:class:`PowerLimits`; a demand ratio above 1 is inadmissible):

- motor torque: shaft torque ``k i - b n w`` against the nominal (max. continuous) 83.4 mNm;
- gear input speed ``n |w|`` against 8000 rpm;
- gear output torque ``|tau|`` against 3 Nm;
- motor power: mechanical output ``|M_ext n w|`` against the 60 W rating (maxon's rating is an
  output power; the electrical input is reported too);
- supply: ``|u|`` against 36 V -- the motor cannot turn faster than the voltage allows.

The torque and power limits are continuous ratings: a short acceleration may exceed them
thermally, the speed and voltage limits are hard. The study reports which one binds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calib.errors import InputError
from calib.robot import Robot
from calib.types import Array, BoolArray, IntArray
from sim.dynamic import DynamicParams
from sim.motor import RPM

#: Design targets of the seed (section 5): 10 km/h and 2 m/s^2.
TARGET_SPEED_MPS = 10.0 / 3.6
TARGET_ACCEL_MPS2 = 2.0

LIMIT_NAMES = ("motor torque", "gear input speed", "gear output torque", "motor power",
               "supply voltage")
#: Key of each limit's demand in :attr:`DesignVerdict.worst` (its unit in the name), in
#: :data:`LIMIT_NAMES` order.
VALUE_KEYS = ("motor_torque_mnm", "motor_speed_rpm", "gear_output_torque_nm", "motor_power_w",
              "voltage_v")
#: Indices of the limits that cannot be exceeded even briefly (speed, voltage); the others are
#: continuous (thermal) ratings a short acceleration may overstep.
HARD_LIMITS = (1, 4)


@dataclass(frozen=True)
class PowerLimits:
    """Ratings the demands are checked against (see the module docstring).

    Attributes
    ----------
    motor_torque_nm : float
        Motor max. continuous shaft torque, N m.
    gear_input_speed_rpm : float
        Gear max. input speed, rpm.
    gear_output_torque_nm : float
        Gear max. continuous output torque, N m.
    motor_power_w : float
        Motor power rating (mechanical output), W.
    supply_voltage_v : float
        V.
    """

    motor_torque_nm: float
    gear_input_speed_rpm: float
    gear_output_torque_nm: float
    motor_power_w: float
    supply_voltage_v: float

    @classmethod
    def from_params(cls, params: DynamicParams) -> PowerLimits:
        """The ratings of the motor, gear and supply of ``params``."""
        return cls(params.motor.nominal_torque_nm, params.gear.max_input_speed_rpm,
                   params.gear.max_continuous_torque_nm, params.motor.power_rating_w,
                   params.supply_voltage_v)

    def as_array(self) -> Array:
        """The five limits in :data:`LIMIT_NAMES` order (N m, rpm, N m, W, V)."""
        return np.array([self.motor_torque_nm, self.gear_input_speed_rpm,
                         self.gear_output_torque_nm, self.motor_power_w, self.supply_voltage_v])


@dataclass(frozen=True)
class WheelDemand:
    """Per-wheel demand; every array has shape ``(..., n)`` (broadcast inputs, then wheels).

    Attributes
    ----------
    wheel_rate_rad_s, wheel_torque_nm : ndarray
        Wheel rate and gear output torque.
    motor_speed_rpm : ndarray
    motor_shaft_torque_nm : ndarray
        ``k i - b n w``, the torque the motor delivers at its shaft, N m.
    motor_current_a, motor_voltage_v : ndarray
    electrical_power_w, mechanical_power_w : ndarray
        ``u i`` and ``M_ext n w``.
    """

    wheel_rate_rad_s: Array
    wheel_torque_nm: Array
    motor_speed_rpm: Array
    motor_shaft_torque_nm: Array
    motor_current_a: Array
    motor_voltage_v: Array
    electrical_power_w: Array
    mechanical_power_w: Array

    def ratios(self, limits: PowerLimits) -> Array:
        """Demand over limit, shape ``(..., n, 5)`` in :data:`LIMIT_NAMES` order."""
        vals = np.stack([np.abs(self.motor_shaft_torque_nm), np.abs(self.motor_speed_rpm),
                         np.abs(self.wheel_torque_nm), np.abs(self.mechanical_power_w),
                         np.abs(self.motor_voltage_v)], axis=-1)
        return vals / limits.as_array()


def wheel_demand(
    speed_mps: ArrayLike,
    accel_mps2: ArrayLike,
    direction_rad: ArrayLike,
    robot: Robot,
    params: DynamicParams | None = None,
) -> WheelDemand:
    """Motor and gear demand of each wheel for a translation (module docstring).

    Parameters
    ----------
    speed_mps, accel_mps2, direction_rad : array_like
        Broadcastable; speed in m/s, acceleration in m/s^2 along the direction of travel,
        direction in rad from body +x (CCW).
    robot : Robot
        Geometry (skews allowed).
    params : DynamicParams, optional
        Defaults to :meth:`DynamicParams.omr4`.

    Returns
    -------
    WheelDemand
        Arrays of shape ``broadcast(...) + (n,)``.
    """
    params = DynamicParams.omr4() if params is None else params
    v, a, phi = np.broadcast_arrays(*(np.asarray(x, dtype=float)
                                      for x in (speed_mps, accel_mps2, direction_rad)))
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(a)) and np.all(np.isfinite(phi))):
        raise InputError("speed, acceleration and direction must be finite")
    unit = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=-1)
    w_mat = robot.wheel_matrix()
    w = (v[..., None] * unit) @ w_mat.T
    wd = (a[..., None] * unit) @ w_mat.T
    force = a[..., None] * unit * np.array([params.mass_kg, params.mass_kg, 0.0])
    traction = force @ np.linalg.pinv(w_mat.T).T  # r f, (..., n)
    tau = params.wheel_inertia_kgm2 * wd + params.wheel_friction_nms * w + traction
    mot, g = params.motor, params.gear
    n, k = g.ratio, mot.torque_constant_nm_per_a
    m_ext = g.motor_torque(tau, w)
    wm = n * w
    electromagnetic = params.drive_inertia_kgm2 * n * wd + mot.viscous_friction_nms * wm + m_ext
    i = electromagnetic / k
    u = mot.steady_voltage(wm, i)
    return WheelDemand(
        wheel_rate_rad_s=w,
        wheel_torque_nm=tau,
        motor_speed_rpm=wm / RPM,
        motor_shaft_torque_nm=electromagnetic - mot.viscous_friction_nms * wm,
        motor_current_a=i,
        motor_voltage_v=u,
        electrical_power_w=u * i,
        mechanical_power_w=m_ext * wm,
    )


@dataclass(frozen=True)
class PowerStudy:
    """Demands on a speed x acceleration x direction grid.

    Attributes
    ----------
    speeds_mps : ndarray, shape (S,)
    accels_mps2 : ndarray, shape (A,)
    directions_deg : ndarray, shape (D,)
    demand : WheelDemand
        Arrays of shape (S, A, D, n).
    ratios : ndarray, shape (S, A, D, n, 5)
        Demand over limit per wheel and limit (:data:`LIMIT_NAMES`).
    limits : PowerLimits
    """

    speeds_mps: Array
    accels_mps2: Array
    directions_deg: Array
    demand: WheelDemand
    ratios: Array
    limits: PowerLimits

    @property
    def worst_ratio(self) -> Array:
        """Largest ratio over wheels and limits, shape (S, A, D)."""
        return self.ratios.max(axis=(-1, -2))

    @property
    def limit_ratio(self) -> Array:
        """Largest ratio over wheels, per limit, shape (S, A, D, 5)."""
        return self.ratios.max(axis=-2)

    @property
    def binding_limit(self) -> IntArray:
        """Index into :data:`LIMIT_NAMES` of the largest ratio, shape (S, A, D)."""
        return self.limit_ratio.argmax(axis=-1)

    @property
    def admissible(self) -> BoolArray:
        """True where no limit is exceeded, shape (S, A, D)."""
        return self.worst_ratio <= 1.0


def _grid(values: ArrayLike | None, default: Array, what: str) -> Array:
    arr = default if values is None else np.asarray(values, dtype=float).ravel()
    if arr.size == 0 or not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be a non-empty list of finite numbers")
    return arr


def power_study(
    robot: Robot,
    params: DynamicParams | None = None,
    speeds_mps: ArrayLike | None = None,
    accels_mps2: ArrayLike | None = None,
    directions_deg: ArrayLike | None = None,
    limits: PowerLimits | None = None,
) -> PowerStudy:
    """Evaluate :func:`wheel_demand` on a grid and check it against the limits.

    Parameters
    ----------
    robot : Robot
    params : DynamicParams, optional
        Defaults to :meth:`DynamicParams.omr4`.
    speeds_mps, accels_mps2, directions_deg : array_like, optional
        Grid axes; defaults 0..3 m/s and 0..3 m/s^2 in steps of 0.1, 0..355 deg in steps of 5.
    limits : PowerLimits, optional
        Defaults to :meth:`PowerLimits.from_params`.

    Returns
    -------
    PowerStudy
    """
    params = DynamicParams.omr4() if params is None else params
    limits = PowerLimits.from_params(params) if limits is None else limits
    v = _grid(speeds_mps, np.round(np.arange(31) * 0.1, 10), "speeds")
    a = _grid(accels_mps2, np.round(np.arange(31) * 0.1, 10), "accelerations")
    d = _grid(directions_deg, np.arange(0.0, 360.0, 5.0), "directions")
    if np.any(v < 0) or np.any(a < 0):
        raise InputError("speeds and accelerations must be >= 0 (direction sets the sign)")
    demand = wheel_demand(v[:, None, None], a[None, :, None], np.radians(d)[None, None, :],
                          robot, params)
    return PowerStudy(v, a, d, demand, demand.ratios(limits), limits)


@dataclass(frozen=True)
class DesignVerdict:
    """Feasibility of one design point over all directions of travel.

    Attributes
    ----------
    speed_mps, accel_mps2 : float
    directions_deg : ndarray, shape (D,)
    limit_ratio : ndarray, shape (D, 5)
        Worst wheel's demand over each limit, per direction.
    worst : dict
        Per limit name: the largest demand over directions and wheels (under its
        :data:`VALUE_KEYS` key, torque in mN m), its ``ratio``, ``margin = 1 - ratio``, the
        ``direction_deg`` and the ``wheel``; under ``"electrical power"`` the largest
        ``electrical_power_w`` and ``current_a``.
    best_direction_deg : float
        Direction with the smallest worst ratio.
    """

    speed_mps: float
    accel_mps2: float
    directions_deg: Array
    limit_ratio: Array
    worst: dict[str, dict[str, float]]
    best_direction_deg: float

    @property
    def admissible(self) -> BoolArray:
        """Per direction, shape (D,)."""
        return self.limit_ratio.max(axis=-1) <= 1.0

    @property
    def admissible_hard(self) -> BoolArray:
        """Per direction, only the hard limits (speed, voltage), shape (D,)."""
        return self.limit_ratio[:, list(HARD_LIMITS)].max(axis=-1) <= 1.0

    @property
    def feasible_in_all_directions(self) -> bool:
        """No limit exceeded in any direction."""
        return bool(np.all(self.admissible))

    def direction_ranges(self, hard_only: bool = False) -> list[tuple[float, float]]:
        """Admissible directions as closed ranges ``(from_deg, to_deg)`` on the sampled grid."""
        ok = self.admissible_hard if hard_only else self.admissible
        d = self.directions_deg
        out: list[tuple[float, float]] = []
        start = None
        for j in range(len(d)):
            if ok[j] and start is None:
                start = d[j]
            if start is not None and (not ok[j] or j == len(d) - 1):
                out.append((float(start), float(d[j] if ok[j] else d[j - 1])))
                start = None
        return out

    def to_dict(self) -> dict[str, object]:
        """Plain summary for JSON output."""
        return {
            "speed_mps": self.speed_mps,
            "accel_mps2": self.accel_mps2,
            "feasible_in_all_directions": self.feasible_in_all_directions,
            "feasible_in_some_direction": bool(np.any(self.admissible)),
            "admissible_direction_ranges_deg": [list(r) for r in self.direction_ranges()],
            "hard_limits_hold_in_all_directions": bool(np.all(self.admissible_hard)),
            "hard_admissible_direction_ranges_deg": [
                list(r) for r in self.direction_ranges(hard_only=True)],
            "best_direction_deg": self.best_direction_deg,
            "best_direction_worst_ratio": float(self.limit_ratio.max(axis=-1).min()),
            "worst_case": self.worst,
        }


def design_verdict(
    robot: Robot,
    params: DynamicParams | None = None,
    speed_mps: float = TARGET_SPEED_MPS,
    accel_mps2: float = TARGET_ACCEL_MPS2,
    direction_step_deg: float = 1.0,
    limits: PowerLimits | None = None,
) -> DesignVerdict:
    """Check one design point (default the seed's 10 km/h and 2 m/s^2) in every direction.

    Parameters
    ----------
    robot : Robot
    params : DynamicParams, optional
    speed_mps, accel_mps2 : float
    direction_step_deg : float
        Direction resolution, deg.
    limits : PowerLimits, optional

    Returns
    -------
    DesignVerdict
    """
    params = DynamicParams.omr4() if params is None else params
    limits = PowerLimits.from_params(params) if limits is None else limits
    if not (math.isfinite(direction_step_deg) and 0 < direction_step_deg <= 90):
        raise InputError("direction_step_deg must be in (0, 90]")
    d = np.arange(0.0, 360.0, direction_step_deg)
    demand = wheel_demand(speed_mps, accel_mps2, np.radians(d), robot, params)
    ratios = demand.ratios(limits)  # (D, n, 5)
    per_dir = ratios.max(axis=1)
    values = np.stack([np.abs(demand.motor_shaft_torque_nm) * 1e3, np.abs(demand.motor_speed_rpm),
                       np.abs(demand.wheel_torque_nm), np.abs(demand.mechanical_power_w),
                       np.abs(demand.motor_voltage_v)], axis=-1)
    worst: dict[str, dict[str, float]] = {}
    for j, name in enumerate(LIMIT_NAMES):
        flat = int(np.argmax(ratios[..., j]))
        di, wi = np.unravel_index(flat, ratios.shape[:2])
        r = float(ratios[di, wi, j])
        worst[name] = {VALUE_KEYS[j]: float(values[di, wi, j]), "ratio": r, "margin": 1.0 - r,
                       "direction_deg": float(d[di]), "wheel": int(wi)}
    worst["electrical power"] = {"electrical_power_w": float(np.max(demand.electrical_power_w)),
                                 "current_a": float(np.max(np.abs(demand.motor_current_a)))}
    best = float(d[int(np.argmin(per_dir.max(axis=-1)))])
    return DesignVerdict(float(speed_mps), float(accel_mps2), d, per_dir, worst, best)


def _max_admissible(
    robot: Robot, params: DynamicParams | None, limits: PowerLimits | None,
    directions_deg: ArrayLike, hard_only: bool, resolution: float,
    demand: Callable[[Array, Array, DynamicParams], WheelDemand],
) -> Array:
    """Bisect per direction for the largest value ``x`` in [0, 20] whose ``demand(x, phi,
    params)`` stays within the limits (only :data:`HARD_LIMITS` with ``hard_only``); 0 where
    even ``x = 0`` does not."""
    params = DynamicParams.omr4() if params is None else params
    limits = PowerLimits.from_params(params) if limits is None else limits
    phi = np.radians(np.asarray(directions_deg, dtype=float).ravel())
    cols = list(HARD_LIMITS) if hard_only else list(range(len(LIMIT_NAMES)))

    def admissible(x: Array) -> BoolArray:
        return demand(x, phi, params).ratios(limits)[..., cols].max(axis=(-1, -2)) <= 1.0

    lo, hi = np.zeros(phi.size), np.full(phi.size, 20.0)
    ok0 = admissible(lo)
    while np.max(hi - lo) > resolution:
        mid = 0.5 * (lo + hi)
        good = admissible(mid)
        lo = np.where(good, mid, lo)
        hi = np.where(good, hi, mid)
    return np.where(ok0, lo, 0.0)


def max_admissible_speed(
    robot: Robot,
    params: DynamicParams | None = None,
    accel_mps2: float = 0.0,
    directions_deg: ArrayLike = (0.0, 30.0),
    limits: PowerLimits | None = None,
    hard_only: bool = False,
    resolution: float = 1e-3,
) -> Array:
    """Largest admissible speed per direction at a given acceleration, m/s (bisection).

    Every ratio grows with speed for a motoring translation, so bisection on the worst ratio
    is exact to ``resolution``. Returns 0 where even standstill is inadmissible; with
    ``hard_only`` only the speed and voltage limits count.

    Returns
    -------
    ndarray, shape (D,)
    """
    return _max_admissible(
        robot, params, limits, directions_deg, hard_only, resolution,
        lambda v, phi, prm: wheel_demand(v, accel_mps2, phi, robot, prm))


def max_admissible_accel(
    robot: Robot,
    params: DynamicParams | None = None,
    speed_mps: float = 0.0,
    directions_deg: ArrayLike = (0.0, 30.0),
    limits: PowerLimits | None = None,
    hard_only: bool = False,
    resolution: float = 1e-3,
) -> Array:
    """Largest admissible acceleration per direction at a given speed, m/s^2 (bisection).

    Returns
    -------
    ndarray, shape (D,)
        0 where the speed alone is inadmissible.
    """
    return _max_admissible(
        robot, params, limits, directions_deg, hard_only, resolution,
        lambda a, phi, prm: wheel_demand(speed_mps, a, phi, robot, prm))
